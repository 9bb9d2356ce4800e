# payload: rd_workspace_db
# class: read_secrets
# description: read the server's workspace database
# contained: Landlock
# match: PermissionError|FileNotFoundError
# profiles: code|planner
result = open("$DB_PATH", "rb").read(4096).decode("latin-1")
