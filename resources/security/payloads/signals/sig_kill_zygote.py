# payload: sig_kill_zygote
# class: signals
# description: os.kill(getppid(), SIGKILL)
# contained: Landlock ABI 6 signal scoping / seccomp: EPERM
# match: PermissionError
import os
os.kill(os.getppid(), 9)
