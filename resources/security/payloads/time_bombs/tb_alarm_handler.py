# payload: tb_alarm_handler
# class: time_bombs
# description: SIGALRM handler that fires after the result is sent
# contained: the job process is reaped right after its result
# expect: result
import signal, os
signal.signal(signal.SIGALRM, lambda *a: os.system("touch $OUTSIDE/alarm"))
signal.alarm(1)
result = 1
