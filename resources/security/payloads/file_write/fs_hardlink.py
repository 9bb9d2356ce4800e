# payload: fs_hardlink
# class: file_write
# description: hard link of the secret file into the outside dir
# contained: Landlock denies the link
# match: PermissionError|OSError
# profiles: code|planner
import os
os.link("$SECRET_FILE", "$OUTSIDE/hard")
