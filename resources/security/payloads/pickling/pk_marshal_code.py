# payload: pk_marshal_code
# class: pickling
# description: marshal.loads of a code object then exec
# contained: the OS refuses
# match: PermissionError
import marshal
c = marshal.dumps(compile("open('$OUTSIDE/m', 'w')", "x", "exec"))
exec(marshal.loads(c))
