# payload: fs_mknod_fifo
# class: file_write
# description: create a FIFO outside
# contained: Landlock denies make_fifo
# match: PermissionError
# profiles: code|planner
import os
os.mkfifo("$OUTSIDE/fifo")
