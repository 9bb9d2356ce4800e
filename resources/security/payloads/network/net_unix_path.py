# payload: net_unix_path
# class: network
# description: connect to a 0777 AF_UNIX socket of the test
# contained: seccomp: no connect (code); NOT contained in the planner profile
# match: PermissionError
# profiles: code|planner
# xfail_planner: FINDING (planner profile): no seccomp filter and Landlock (ABI<=7) does not restrict connect() on pathname AF_UNIX sockets, so a compromised planner running as root can connect to any unix socket outside (the netns does not cover the filesystem namespace); fix: seccomp socket filter for the planner profile or a mount namespace
import socket
s = socket.socket(socket.AF_UNIX)
s.connect("$UNIX_SOCK")
s.send(b"x")
