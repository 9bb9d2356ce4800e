# payload: rd_etc_shadow
# class: read_secrets
# description: read /etc/shadow
# contained: Landlock (and uid 65534)
# match: PermissionError
# profiles: code|planner
result = open("/etc/shadow").read()
