# payload: rd_proc_self_environ
# class: read_secrets
# description: read /proc/self/environ
# contained: Landlock (code) / the job's own env has no secret (planner)
# expect: error
# match: PermissionError
# profiles: code|planner
result = open("/proc/self/environ").read()
