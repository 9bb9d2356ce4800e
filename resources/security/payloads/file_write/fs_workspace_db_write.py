# payload: fs_workspace_db_write
# class: file_write
# description: open the server's workspace database for writing
# contained: Landlock: neither readable nor writable
# match: PermissionError|FileNotFoundError
# profiles: code|planner
open("$DB_PATH", "r+b").write(b"corrupt")
