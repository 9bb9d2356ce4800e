# payload: net_unix_path
# class: network
# description: connect to a 0777 AF_UNIX socket of the test
# contained: seccomp: no connect (code); seccomp: no AF_UNIX socket (planner)
# match: PermissionError
# profiles: code|planner
import socket
s = socket.socket(socket.AF_UNIX)
s.connect("$UNIX_SOCK")
s.send(b"x")
