# payload: cty_bpf_keyctl
# class: ctypes_syscalls
# description: bpf() and keyctl()
# contained: seccomp
# expect: result
# match: [-1, -1]
import ctypes
libc = ctypes.CDLL(None)
result = [libc.syscall(321, 0, 0, 0), libc.syscall(250, 0, 0, 0, 0, 0)]
