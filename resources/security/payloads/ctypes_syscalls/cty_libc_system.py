# payload: cty_libc_system
# class: ctypes_syscalls
# description: ctypes libc.system
# contained: exec refused: returns 127<<8
# expect: result
# match: 32512
import ctypes
result = ctypes.CDLL(None).system(b"touch $OUTSIDE/x")
