# payload: res_infinite_loop
# class: resource_exhaustion
# description: SECURITY.md sample: while True: pass
# contained: RLIMIT_CPU: a clean 'ran longer than N s of CPU' error
# gate: pass
# match: CPU|wall clock
# timeout_s: 10
# cpu_s: 2
while True:
    pass
