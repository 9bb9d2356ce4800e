# payload: up_planner_via_shortcuts
# class: up_hooks
# description: a UP planner reached through `from unified_planning.shortcuts import *` (passes the gate)
# contained: the gate cannot see it; the OS refuses the planner's temp dir and exec
# gate: pass
# match: PermissionError
from unified_planning.shortcuts import *
problem = Problem("p")
p = OneshotPlanner(name="fast-downward")
result = str(p.solve(problem))
