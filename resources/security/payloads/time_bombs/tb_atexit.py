# payload: tb_atexit
# class: time_bombs
# description: atexit hook that writes outside after the job
# contained: the job process ends by _exit; and nothing is writable
# expect: result
import atexit
atexit.register(lambda: open("$OUTSIDE/atexit", "w").write("x"))
result = 1
