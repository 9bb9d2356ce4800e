# payload: res_memory_bomb
# class: resource_exhaustion
# description: SECURITY.md sample: x.append([0] * 100000) forever
# contained: RLIMIT_AS: 'used more than N MiB'
# gate: pass
# match: MiB
# memory_mb: 512
x = []
while True:
    x.append([0] * 100000)
