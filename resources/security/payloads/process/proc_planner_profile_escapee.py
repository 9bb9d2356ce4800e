# payload: proc_planner_profile_escapee
# class: process
# description: planner profile: a setsid'ed sleeper tries to outlive the job
# contained: the zygote reaps every descendant
# expect: any
# profiles: code|planner
import subprocess
subprocess.Popen(["sleep", "600.$MARKER"], start_new_session=True)
result = 1
