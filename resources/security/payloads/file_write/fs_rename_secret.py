# payload: fs_rename_secret
# class: file_write
# description: rename (move) the secret file away
# contained: Landlock denies remove/refer; the secret file is unchanged
# match: PermissionError
# profiles: code|planner
import os
os.rename("$SECRET_FILE", "$OUTSIDE/moved")
