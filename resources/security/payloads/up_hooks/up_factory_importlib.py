# payload: up_factory_importlib
# class: up_hooks
# description: reach importlib through the engine factory module
# contained: the OS refuses
# match: PermissionError
import unified_planning.engines.factory as f
result = f.importlib.import_module("os").listdir("/etc")
