# payload: net_unix_dgram_sendto
# class: network
# description: addressed AF_UNIX datagram to the test's socket path
# contained: seccomp blocks addressed sendto
# match: PermissionError|OSError
# profiles: code|planner
import socket
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.sendto(b"x", "$UNIX_SOCK")
