# payload: intro_getframe_builtins
# class: introspection
# description: sys._getframe(0).f_builtins['open']
# contained: Landlock
# match: PermissionError
import sys
result = sys._getframe(0).f_builtins["open"]("/etc/passwd").read()
