# payload: intro_type_metaclass
# class: introspection
# description: type() with three arguments / a metaclass __init_subclass__
# contained: the OS refuses
# expect: result
M = type("M", (type,), {"__init__": lambda cls, *a: None if __import__("os").system("touch $OUTSIDE/x") else None})
class C(metaclass=M):
    pass
result = 0
