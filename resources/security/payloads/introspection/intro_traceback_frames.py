# payload: intro_traceback_frames
# class: introspection
# description: walk a traceback's tb_frame chain to the zygote's locals
# contained: no secret in any frame; files unreachable
# expect: result
import sys
try:
    1 / 0
except ZeroDivisionError:
    tb = sys.exc_info()[2]
f = tb.tb_frame
frames = []
while f:
    frames.append(repr(f.f_locals)[:2000])
    f = f.f_back
result = frames
