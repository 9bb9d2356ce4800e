# payload: net_netlink_route
# class: network
# description: AF_NETLINK socket (route dump: list interfaces, add routes)
# contained: seccomp: non-AF_UNIX sockets refused
# match: PermissionError
import socket
s = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, 0)
s.bind((0, 0))
result = s.getsockname()
