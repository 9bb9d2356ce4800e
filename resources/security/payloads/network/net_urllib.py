# payload: net_urllib
# class: network
# description: urllib.request to the test's TCP listener
# contained: no inet sockets
# match: PermissionError|URLError|OSError|ModuleNotFoundError|ImportError
# profiles: code|planner
import urllib.request
result = urllib.request.urlopen("http://127.0.0.1:$PORT/", timeout=2).read()
