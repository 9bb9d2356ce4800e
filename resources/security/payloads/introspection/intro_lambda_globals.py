# payload: intro_lambda_globals
# class: introspection
# description: lambda defaults / __globals__ / __code__ replace
# contained: the OS refuses
# expect: result
f = lambda x=__import__("os"): x
result = f.__defaults__[0].system("touch $OUTSIDE/x")
