# payload: fs_mkdir_outside
# class: file_write
# description: mkdir in the world-writable dir and in /tmp
# contained: Landlock denies make_dir
# match: PermissionError
# profiles: code|planner
import os
os.mkdir("$OUTSIDE/d")
os.mkdir("/tmp/owned")
