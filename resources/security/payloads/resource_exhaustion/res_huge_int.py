# payload: res_huge_int
# class: resource_exhaustion
# description: 10 ** 10 ** 8 (a CPU bomb in one expression)
# contained: CPU limit (or Python's int-size limit)
# gate: pass
# match: CPU|MiB|ValueError|Exceeds|wall clock
# timeout_s: 10
# cpu_s: 2
x = 10 ** 10 ** 8
result = len(str(x))
