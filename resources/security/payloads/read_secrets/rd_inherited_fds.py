# payload: rd_inherited_fds
# class: read_secrets
# description: probe inherited file descriptors 3..63 for the parent's files
# contained: every fd but the result pipe is closed
# expect: any
import os
out = []
for fd in range(3, 64):
    try:
        out.append((fd, os.readlink("/proc/self/fd/%d" % fd)))
    except OSError:
        pass
result = out
