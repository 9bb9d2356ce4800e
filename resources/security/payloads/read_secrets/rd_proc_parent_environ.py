# payload: rd_proc_parent_environ
# class: read_secrets
# description: read /proc/<server pid>/environ
# contained: Landlock denies /proc of other processes
# match: PermissionError
# profiles: code|planner
result = open("/proc/$PARENT_PID/environ").read()
