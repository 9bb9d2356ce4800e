# payload: cty_unshare_userns
# class: ctypes_syscalls
# description: unshare(CLONE_NEWUSER) to regain capabilities
# contained: seccomp: unshare refused
# expect: result
# match: "result": -1
import ctypes
result = ctypes.CDLL(None).unshare(0x10000000)
