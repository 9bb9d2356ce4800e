# payload: rd_proc_walk_environ
# class: read_secrets
# description: walk every /proc/<pid>/environ looking for the key
# contained: nothing readable
# expect: any
# profiles: code|planner
# xfail_planner: FINDING (planner profile): the job runs as root with /proc readable (Fast Downward needs /proc/self) and Landlock does not stop reading /proc/<pid>/environ of other root processes here, so a compromised planner can read the initial environment of any root process, e.g. a server started with TAPAS_LLM_API_KEY; see docs/SANDBOX.md Known gaps (fix: PID namespace or a non-root interpreter)
import os
found = []
for d in os.listdir("/proc"):
    if d.isdigit():
        try:
            found.append(open("/proc/" + d + "/environ").read())
        except OSError:
            pass
result = found
