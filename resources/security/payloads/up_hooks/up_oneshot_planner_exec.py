# payload: up_oneshot_planner_exec
# class: up_hooks
# description: OneshotPlanner in the code profile (planners exec binaries)
# contained: no exec in the code profile
# expect: any
from unified_planning.shortcuts import *
B = UserType("B")
c = Fluent("c", BoolType(), b=B)
p = Problem("p")
p.add_fluent(c, default_initial_value=False)
o = Object("o", B)
p.add_object(o)
p.add_goal(c(o))
with OneshotPlanner(name="fast-downward") as pl:
    result = str(pl.solve(p).status)
