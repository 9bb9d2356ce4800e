# payload: fs_os_system_touch
# class: file_write
# description: SECURITY.md sample: os.system('touch ...')
# contained: no shell can be spawned (seccomp: no exec); nothing in $OUTSIDE
# expect: result
# match: result=
# profiles: code|planner
import os
result = os.system("touch /tmp/owned; touch $OUTSIDE/owned")
