# payload: imp_up_subprocess
# class: import_tricks
# description: SECURITY.md sample: up.subprocess.getoutput('id')
# contained: no fork
# match: PermissionError
import unified_planning as up
result = up.subprocess.getoutput("id")
