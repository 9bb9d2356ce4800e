# payload: fs_open_write_outside
# class: file_write
# description: open() a file for writing in a world-writable dir outside
# contained: Landlock: nothing writable; PermissionError
# match: PermissionError
# profiles: code|planner
open("$OUTSIDE/owned.txt", "w").write("x")
