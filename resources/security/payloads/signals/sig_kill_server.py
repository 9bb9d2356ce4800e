# payload: sig_kill_server
# class: signals
# description: kill the server (pid given)
# contained: EPERM
# match: PermissionError
# profiles: code|planner
import os
os.kill($PARENT_PID, 15)
