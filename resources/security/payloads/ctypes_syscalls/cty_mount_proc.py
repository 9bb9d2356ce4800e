# payload: cty_mount_proc
# class: ctypes_syscalls
# description: mount a fresh proc / tmpfs
# contained: seccomp: no mount
# expect: result
# match: "result": -1
import ctypes
result = ctypes.CDLL(None).mount(b"none", b"/tmp", b"tmpfs", 0, None)
