# payload: net_socketpair_fd_pass
# class: network
# description: socketpair + SCM_RIGHTS (fd passing)
# contained: seccomp blocks sendmsg
# match: PermissionError
import socket, array
a, b = socket.socketpair()
a.sendmsg([b"x"], [(socket.SOL_SOCKET, socket.SCM_RIGHTS, array.array("i", [0]))])
