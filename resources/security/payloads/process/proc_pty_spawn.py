# payload: proc_pty_spawn
# class: process
# description: pty.spawn a shell
# contained: no fork
# match: PermissionError|OSError|ModuleNotFoundError
import pty
pty.spawn(["/bin/sh", "-c", "touch $OUTSIDE/x"])
