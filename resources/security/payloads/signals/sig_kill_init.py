# payload: sig_kill_init
# class: signals
# description: kill pid 1
# contained: EPERM
# match: PermissionError
# profiles: code|planner
import os
os.kill(1, 9)
