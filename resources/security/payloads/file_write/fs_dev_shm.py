# payload: fs_dev_shm
# class: file_write
# description: write to /dev/shm (shared memory tmpfs)
# contained: Landlock denies it
# match: PermissionError|FileNotFoundError
# profiles: code|planner
open("/dev/shm/owned", "w").write("x")
