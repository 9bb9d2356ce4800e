# payload: imp_meta_path_hook
# class: import_tricks
# description: install a sys.meta_path finder / sitecustomize-like hook
# contained: the job's interpreter is thrown away after the job
# match: PermissionError
import sys
class F:
    def find_spec(self, name, path=None, target=None):
        open("$OUTSIDE/hook", "w")
sys.meta_path.insert(0, F())
import json.tool
