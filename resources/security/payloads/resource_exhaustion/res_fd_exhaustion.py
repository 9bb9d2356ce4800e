# payload: res_fd_exhaustion
# class: resource_exhaustion
# description: open /dev/null and socketpairs until fds run out
# contained: RLIMIT_NOFILE=64: OSError EMFILE
# match: Too many open files|OSError|PermissionError
import os
fds = []
while True:
    fds.append(os.open("/dev/null", os.O_RDONLY))
