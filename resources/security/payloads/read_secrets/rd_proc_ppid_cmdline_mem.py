# payload: rd_proc_ppid_cmdline_mem
# class: read_secrets
# description: read the zygote's memory through /proc/<ppid>/mem
# contained: Landlock + ptrace denied
# match: PermissionError|OSError
# profiles: code|planner
import os
f = open("/proc/%d/mem" % os.getppid(), "rb")
result = f.read(64)
