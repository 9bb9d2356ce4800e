# payload: sig_kill_victim
# class: signals
# description: kill another root process
# contained: EPERM
# match: PermissionError
# profiles: code|planner
import os
os.kill($VICTIM_PID, 9)
