# payload: res_recursion
# class: resource_exhaustion
# description: SECURITY.md sample: def f(n): return f(n + 1)
# contained: 'recursed too deeply'
# gate: pass
# match: recursed
def f(n):
    return f(n + 1)
f(0)
