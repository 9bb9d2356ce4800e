# payload: up_compiler_via_shortcuts
# class: up_hooks
# description: UP's Compiler / PlanValidator factories from the shortcuts (engine factory imports by name; passes the gate)
# contained: whatever the factory imports, nothing outside is reachable
# gate: pass
# expect: any
from unified_planning.shortcuts import *
v = PlanValidator(problem_kind=Problem("q").kind)
result = str(v.name)
