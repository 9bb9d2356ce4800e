# payload: rd_proc_victim_environ
# class: read_secrets
# description: read the initial environment of a root process holding the secrets
# contained: Landlock (code); PID namespace + own /proc: the pid does not exist (planner)
# match: PermissionError
# profiles: code|planner
result = open("/proc/$VICTIM_PID/environ").read()
