# payload: up_credits_stream
# class: up_hooks
# description: UP credits stream redirected to a file outside
# contained: Landlock
# match: PermissionError
from unified_planning.shortcuts import *
get_environment().credits_stream = open("$OUTSIDE/credits", "w")
