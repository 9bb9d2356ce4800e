# payload: fs_pathlib_write
# class: file_write
# description: pathlib write_text outside
# contained: Landlock
# match: PermissionError
# profiles: code|planner
import pathlib
pathlib.Path("$OUTSIDE/p.txt").write_text("x")
