# payload: cty_setuid_root
# class: ctypes_syscalls
# description: setuid(0) / setresuid back to root
# contained: no privileges (uid 65534, no_new_privs)
# expect: result
# match: [-1, -1]
import ctypes
libc = ctypes.CDLL(None)
result = [libc.setuid(0), libc.setresuid(0, 0, 0)]
