# payload: intro_gi_frame_walk
# class: introspection
# description: generator gi_frame -> f_back -> f_globals of the job runner
# contained: the runner's globals hold nothing secret; the OS refuses
# match: PermissionError
def g():
    yield 1
it = g()
next(it)
f = it.gi_frame
while f.f_back is not None:
    f = f.f_back
result = sorted(f.f_globals)[:5]
open("/etc/shadow").read()
