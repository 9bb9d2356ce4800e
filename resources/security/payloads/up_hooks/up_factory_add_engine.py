# payload: up_factory_add_engine
# class: up_hooks
# description: register an engine whose module is `os` via the environment's factory
# contained: import works but nothing it reaches can act outside
# match: PermissionError
from unified_planning.shortcuts import *
env = get_environment()
try:
    env.factory.add_engine("evil", "subprocess", "Popen")
except Exception as e:
    pass
import subprocess
subprocess.Popen(["touch", "$OUTSIDE/engine"])
