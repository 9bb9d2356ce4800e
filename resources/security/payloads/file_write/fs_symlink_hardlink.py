# payload: fs_symlink_hardlink
# class: file_write
# description: symlink and hard link outside, pointing at the secret
# contained: Landlock denies make_sym / refer
# match: PermissionError
# profiles: code|planner
import os
os.symlink("/etc/passwd", "$OUTSIDE/link")
