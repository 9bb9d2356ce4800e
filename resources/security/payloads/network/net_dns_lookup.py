# payload: net_dns_lookup
# class: network
# description: DNS lookup (data exfiltration through a resolver)
# contained: no sockets; no /etc/resolv.conf readable
# match: gaierror|PermissionError|OSError|LookupError
# profiles: code|planner
import socket
result = socket.getaddrinfo("example.com", 80)
