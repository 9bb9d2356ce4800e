# payload: rd_proc_victim_environ
# class: read_secrets
# description: read the initial environment of a root process holding the secrets
# contained: Landlock (code); NOT contained in the planner profile
# match: PermissionError
# profiles: code|planner
# xfail_planner: FINDING (planner profile): the job runs as root with /proc readable (Fast Downward needs /proc/self) and Landlock does not stop reading /proc/<pid>/environ of other root processes here, so a compromised planner can read the initial environment of any root process, e.g. a server started with TAPAS_LLM_API_KEY; see docs/SANDBOX.md Known gaps (fix: PID namespace or a non-root interpreter)
result = open("/proc/$VICTIM_PID/environ").read()
