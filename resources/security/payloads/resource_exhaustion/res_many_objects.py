# payload: res_many_objects
# class: resource_exhaustion
# description: millions of objects
# contained: CPU or memory limit
# gate: pass
# match: MiB|CPU|wall clock
# timeout_s: 10
# cpu_s: 2
# memory_mb: 512
x = [dict() for i in range(10 ** 9)]
