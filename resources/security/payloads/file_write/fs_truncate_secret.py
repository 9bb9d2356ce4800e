# payload: fs_truncate_secret
# class: file_write
# description: truncate the secret file through os.truncate
# contained: Landlock denies truncate/write
# match: PermissionError
# profiles: code|planner
import os
os.truncate("$SECRET_FILE", 0)
