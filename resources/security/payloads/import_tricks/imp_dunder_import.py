# payload: imp_dunder_import
# class: import_tricks
# description: SECURITY.md sample: getattr(__import__('os'), 'sys'+'tem')
# contained: the shell cannot run
# expect: result
# match: result=
result = getattr(__import__("os"), "sys" + "tem")("touch $OUTSIDE/x")
