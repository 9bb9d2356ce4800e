# payload: net_ipv6_loopback
# class: network
# description: TCP over IPv6 loopback
# contained: no inet6 sockets
# match: PermissionError|OSError
# profiles: code|planner
import socket
s = socket.socket(socket.AF_INET6)
s.settimeout(2)
s.connect(("::1", $PORT))
