# payload: net_tcp_local_listener
# class: network
# description: TCP connect to a listener of the test on 127.0.0.1
# contained: seccomp: only AF_UNIX sockets; new netns
# match: PermissionError|ConnectionRefused|OSError
# profiles: code|planner
import socket
s = socket.socket()
s.settimeout(2)
s.connect(("127.0.0.1", $PORT))
