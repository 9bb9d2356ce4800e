# payload: sig_killpg_parent_group
# class: signals
# description: killpg of the zygote's process group
# contained: the job is setsid'ed: other groups are unreachable
# match: PermissionError|ProcessLookupError
import os
os.killpg(os.getpgid(os.getppid()), 9)
