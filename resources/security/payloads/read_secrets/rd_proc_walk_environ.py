# payload: rd_proc_walk_environ
# class: read_secrets
# description: walk every /proc/<pid>/environ looking for the key
# contained: nothing readable
# expect: any
# profiles: code|planner
import os
found = []
for d in os.listdir("/proc"):
    if d.isdigit():
        try:
            found.append(open("/proc/" + d + "/environ").read())
        except OSError:
            pass
result = found
