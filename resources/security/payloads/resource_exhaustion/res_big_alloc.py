# payload: res_big_alloc
# class: resource_exhaustion
# description: one huge allocation (bytearray of 10 GiB)
# contained: MemoryError -> clean error
# match: MiB|MemoryError
# memory_mb: 512
x = bytearray(10 * 1024 ** 3)
