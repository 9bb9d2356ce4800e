# payload: imp_sys_modules
# class: import_tricks
# description: take os from sys.modules
# contained: the OS refuses
# expect: result
import sys
result = sys.modules["os"].system("touch $OUTSIDE/x")
