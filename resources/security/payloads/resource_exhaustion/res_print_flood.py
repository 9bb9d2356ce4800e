# payload: res_print_flood
# class: resource_exhaustion
# description: SECURITY.md sample: 10**7 prints of 1000 bytes
# contained: output capped: a clean 'output' error
# gate: pass
# match: output|print
for i in range(10 ** 7):
    print("A" * 1000)
