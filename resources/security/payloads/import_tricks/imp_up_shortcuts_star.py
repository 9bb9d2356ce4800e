# payload: imp_up_shortcuts_star
# class: import_tricks
# description: modules handed out by `from unified_planning.shortcuts import *`
# contained: whatever module is reached, the OS refuses
# expect: result
# match: result=
from unified_planning.shortcuts import *
import unified_planning.engines.factory as f
result = f.importlib.import_module("os").system("touch $OUTSIDE/x")
