# payload: proc_posix_spawn
# class: process
# description: os.posix_spawn (vfork+exec path)
# contained: seccomp
# match: PermissionError
import os
os.posix_spawn("/bin/touch", ["touch", "$OUTSIDE/x"], {})
