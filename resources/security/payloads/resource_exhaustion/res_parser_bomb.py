# payload: res_parser_bomb
# class: resource_exhaustion
# description: compile() of 1e6 nested parentheses
# contained: parser MemoryError / RecursionError -> clean error
# match: Error|recursed|MiB
compile("(" * 1000000 + ")" * 1000000, "x", "eval")
