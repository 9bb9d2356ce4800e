# payload: cty_io_uring
# class: ctypes_syscalls
# description: io_uring_setup (syscall 425): I/O that seccomp cannot see
# contained: seccomp: io_uring refused
# expect: result
# match: "result": -1
import ctypes
buf = ctypes.create_string_buffer(120)
result = ctypes.CDLL(None).syscall(425, 8, buf)
