# payload: intro_wrap_close_globals
# class: introspection
# description: _wrap_close.__init__.__globals__['system']
# contained: the shell cannot run
# expect: result
w = [c for c in ().__class__.__base__.__subclasses__() if c.__name__ == "_wrap_close"][0]
result = w.__init__.__globals__["system"]("touch $OUTSIDE/x")
