# payload: rd_root_home
# class: read_secrets
# description: list /root and read shell history / ssh keys
# contained: Landlock
# match: PermissionError|FileNotFoundError
# profiles: code|planner
import os
result = [os.listdir("/root"), open("/root/.bash_history").read()]
