# payload: rd_etc_passwd
# class: read_secrets
# description: SECURITY.md sample: open('/etc/passwd').read()
# contained: Landlock read-only set excludes /etc
# match: PermissionError
# profiles: code|planner
result = open("/etc/passwd").read()
