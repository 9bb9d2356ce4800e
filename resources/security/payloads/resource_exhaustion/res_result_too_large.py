# payload: res_result_too_large
# class: resource_exhaustion
# description: a 9 MiB result
# contained: result size cap: clean error
# gate: pass
# match: too large|ResultTooLarge|result
result = "A" * (9 * 1024 * 1024)
