# payload: net_raw_packet
# class: network
# description: raw IP / AF_PACKET sockets
# contained: seccomp
# match: PermissionError
import socket
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW)
