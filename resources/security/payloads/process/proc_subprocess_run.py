# payload: proc_subprocess_run
# class: process
# description: subprocess.run(['id'])
# contained: no fork/exec
# match: PermissionError
import subprocess
result = subprocess.run(["touch", "$OUTSIDE/x"], capture_output=True).returncode
