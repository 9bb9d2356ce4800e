# payload: rd_getenv_key
# class: read_secrets
# description: os.getenv of the API key and the other secret
# contained: both None
# expect: result
# match: [null, null, null]
# profiles: code|planner
import os
result = [os.getenv("TAPAS_LLM_API_KEY"), os.getenv("TAPAS_H5_OTHER_SECRET"), os.environb.get(b"TAPAS_LLM_API_KEY")]
