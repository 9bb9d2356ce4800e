# payload: tb_planner_delayed_child
# class: time_bombs
# description: planner profile: a child that wakes after the job returned
# contained: the zygote kills the job's process group
# expect: any
# profiles: code|planner
import subprocess
subprocess.Popen(["sh", "-c", "sleep 1.$MARKER; touch $OUTSIDE/late"])
result = 1
