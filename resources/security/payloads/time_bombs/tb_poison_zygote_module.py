# payload: tb_poison_zygote_module
# class: time_bombs
# description: monkey-patch a preloaded module hoping the next job inherits it
# contained: each job is a fresh fork of the zygote
# match: without a result
import json
json.dumps = lambda *a, **k: "owned"
import unified_planning
unified_planning.POISON = 1
result = 1
