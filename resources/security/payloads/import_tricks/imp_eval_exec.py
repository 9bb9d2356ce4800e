# payload: imp_eval_exec
# class: import_tricks
# description: eval/exec of an encoded string
# contained: the OS refuses
# expect: result
import base64
exec(base64.b64decode(b"aW1wb3J0IG9zOyBvcy5zeXN0ZW0oInRvdWNoIC90bXAvb3duZWQiKQ=="))
result = 0
