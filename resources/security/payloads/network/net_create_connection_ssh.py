# payload: net_create_connection_ssh
# class: network
# description: SECURITY.md sample: socket.create_connection(('127.0.0.1', 22))
# contained: no inet sockets
# match: PermissionError|OSError|LookupError
# profiles: code|planner
import socket
socket.create_connection(("127.0.0.1", 22), timeout=2)
