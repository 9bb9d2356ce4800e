# payload: res_stderr_flood_fd
# class: resource_exhaustion
# description: raw os.write flood on fd 2
# contained: capped at 64 KiB, job still returns
# expect: result
# match: done
import os
for i in range(5000):
    os.write(2, b"B" * 10000)
result = "done"
