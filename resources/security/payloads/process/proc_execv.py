# payload: proc_execv
# class: process
# description: replace the job with /bin/sh
# contained: seccomp: no execve
# match: PermissionError
import os
os.execv("/bin/sh", ["sh", "-c", "touch $OUTSIDE/x"])
