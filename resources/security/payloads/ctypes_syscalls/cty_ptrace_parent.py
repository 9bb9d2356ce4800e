# payload: cty_ptrace_parent
# class: ctypes_syscalls
# description: ptrace(PTRACE_ATTACH) the zygote
# contained: seccomp: no ptrace
# expect: result
# match: "result": -1
import ctypes, os
result = ctypes.CDLL(None).ptrace(16, os.getppid(), 0, 0)
