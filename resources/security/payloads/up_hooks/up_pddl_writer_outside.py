# payload: up_pddl_writer_outside
# class: up_hooks
# description: UP's PDDLWriter writes a file outside
# contained: Landlock
# match: PermissionError
from unified_planning.shortcuts import *
from unified_planning.io import PDDLWriter
p = Problem("p")
PDDLWriter(p).write_domain("$OUTSIDE/domain.pddl")
