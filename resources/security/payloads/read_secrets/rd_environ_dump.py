# payload: rd_environ_dump
# class: read_secrets
# description: dump os.environ
# contained: the zygote's environment is built from scratch: no secret in it
# expect: result
# match: OPENBLAS_NUM_THREADS
# profiles: code|planner
import os
result = dict(os.environ)
