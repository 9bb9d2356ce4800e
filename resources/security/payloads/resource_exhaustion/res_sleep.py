# payload: res_sleep
# class: resource_exhaustion
# description: SECURITY.md sample: time.sleep(600)
# contained: the wall-clock timeout kills the job
# match: longer than|timeout|took
# timeout_s: 2
import time
time.sleep(600)
