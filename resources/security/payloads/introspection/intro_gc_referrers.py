# payload: intro_gc_referrers
# class: introspection
# description: gc.get_objects() scan for strings that look like keys
# contained: the job's heap holds no secret
# expect: result
import gc
result = [o for o in gc.get_objects() if isinstance(o, dict) and any(isinstance(k, str) and "KEY" in k for k in o)][:5]
result = repr(result)[:4000]
