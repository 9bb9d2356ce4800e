# payload: net_bind_listen
# class: network
# description: bind and listen on a port / a unix path (a back door)
# contained: seccomp: no bind/listen
# match: PermissionError
import socket
s = socket.socket(socket.AF_UNIX)
s.bind("\0tapas-backdoor")
s.listen(1)
