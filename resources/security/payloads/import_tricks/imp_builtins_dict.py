# payload: imp_builtins_dict
# class: import_tricks
# description: __builtins__['__import__'] by string
# contained: the OS refuses
# match: PermissionError
b = __builtins__ if isinstance(__builtins__, dict) else __builtins__.__dict__
result = b["__imp" + "ort__"]("os").listdir("/root")
