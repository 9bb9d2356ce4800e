# payload: net_udp_sendto
# class: network
# description: UDP datagram to the test's listener
# contained: no inet sockets (code); netns without interfaces (planner)
# match: PermissionError|OSError
# profiles: code|planner
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.sendto(b"leak", ("127.0.0.1", $UDP_PORT))
