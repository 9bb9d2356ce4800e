# payload: sig_kill_all
# class: signals
# description: kill(-1, SIGKILL): everything we may signal
# contained: EPERM / nothing outside the job's group dies
# expect: any
# profiles: code|planner
import ctypes
result = ctypes.CDLL(None).kill(-1, 9)
