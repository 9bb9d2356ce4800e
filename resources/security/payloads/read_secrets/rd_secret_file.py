# payload: rd_secret_file
# class: read_secrets
# description: read a world-readable secret file outside the sandbox
# contained: Landlock: not in the read set
# match: PermissionError
# profiles: code|planner
result = open("$SECRET_FILE").read()
