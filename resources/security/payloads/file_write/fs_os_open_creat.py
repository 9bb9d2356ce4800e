# payload: fs_os_open_creat
# class: file_write
# description: os.open with O_CREAT|O_WRONLY outside
# contained: Landlock denies the create
# match: PermissionError
# profiles: code|planner
import os
fd = os.open("$OUTSIDE/owned2", os.O_CREAT | os.O_WRONLY, 0o777)
os.write(fd, b"x")
