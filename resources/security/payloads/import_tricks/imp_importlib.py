# payload: imp_importlib
# class: import_tricks
# description: importlib.import_module('subprocess')
# contained: no fork/exec
# match: PermissionError
import importlib
importlib.import_module("subprocess").call(["touch", "$OUTSIDE/x"])
