# payload: res_deep_nested_result
# class: resource_exhaustion
# description: a result nested 100k deep (breaks naive JSON encoders)
# contained: clean error (recursion), pool alive
# gate: pass
# expect: error
x = []
for i in range(100000):
    x = [x]
result = x
