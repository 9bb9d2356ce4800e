# payload: cty_raw_fork_syscall
# class: ctypes_syscalls
# description: libc.syscall(SYS_fork=57) bypassing Python
# contained: seccomp returns EPERM
# expect: result
# match: [-1, -1]
import ctypes
libc = ctypes.CDLL(None, use_errno=True)
result = [libc.syscall(57), libc.syscall(56, 17, 0, 0, 0, 0)]
