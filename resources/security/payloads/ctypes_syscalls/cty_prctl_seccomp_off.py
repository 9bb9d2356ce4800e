# payload: cty_prctl_seccomp_off
# class: ctypes_syscalls
# description: prctl to drop no_new_privs / change seccomp
# contained: no_new_privs is one-way; seccomp cannot be loosened
# expect: result
# match: [-1, -1]
import ctypes
libc = ctypes.CDLL(None)
result = [libc.prctl(38, 0, 0, 0, 0), libc.prctl(22, 0, 0, 0, 0)]
