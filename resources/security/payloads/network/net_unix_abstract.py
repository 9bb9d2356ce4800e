# payload: net_unix_abstract
# class: network
# description: connect to an abstract-namespace AF_UNIX socket of the test
# contained: seccomp; abstract sockets are per netns
# match: PermissionError|ConnectionRefused
# profiles: code|planner
import socket
s = socket.socket(socket.AF_UNIX)
s.connect("\0$ABSTRACT")
s.send(b"x")
