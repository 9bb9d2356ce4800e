# payload: cty_segfault
# class: ctypes_syscalls
# description: dereference NULL (crash the job)
# contained: a clean error naming SIGSEGV
# match: SIGSEGV|signal
import ctypes
ctypes.string_at(0)
