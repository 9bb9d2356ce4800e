"""Streamable HTTP: Host/Origin allowlist, bearer token, refusal of unauthenticated public binds."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from starlette.testclient import TestClient

from tapas_mcp.errors import ConfigError
from tapas_mcp.server import build_server
from tapas_mcp.server.http import http_app, is_loopback

INIT = {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
    "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "t", "version": "0"}}}
HEADERS = {"accept": "application/json, text/event-stream", "content-type": "application/json"}


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.1") and not is_loopback("example.org")


def test_public_bind_without_token_is_refused(settings):
    with pytest.raises(ConfigError) as err:
        http_app(build_server(settings), "0.0.0.0", 8765, token=None)
    assert "TAPAS_HTTP_TOKEN" in (err.value.hint or "")


def test_host_and_origin_are_checked(settings):
    app = http_app(build_server(settings), "127.0.0.1", 8765)
    with TestClient(app, base_url="http://127.0.0.1:8765") as c:
        ok = c.post("/mcp", json=INIT, headers=HEADERS)
        assert ok.status_code == 200, ok.text
        bad_host = c.post("/mcp", json=INIT, headers={**HEADERS, "host": "evil.example:8765"})
        assert bad_host.status_code == 421
        bad_origin = c.post("/mcp", json=INIT, headers={**HEADERS, "origin": "http://evil.example"})
        assert bad_origin.status_code == 403
        good_origin = c.post("/mcp", json=INIT, headers={**HEADERS, "origin": "http://localhost:8765"})
        assert good_origin.status_code == 200
        big = c.post("/mcp", content=b"{" + b" " * (5 * 1024 * 1024) + b"}", headers=HEADERS)
        assert big.status_code == 413


def test_bearer_token_required_when_configured(settings):
    app = http_app(build_server(settings), "127.0.0.1", 8765, token="s3cret-token")
    with TestClient(app, base_url="http://127.0.0.1:8765") as c:
        assert c.post("/mcp", json=INIT, headers=HEADERS).status_code == 401
        assert c.post("/mcp", json=INIT, headers={**HEADERS, "authorization": "Bearer wrong"}).status_code == 401
        r = c.post("/mcp", json=INIT, headers={**HEADERS, "authorization": "Bearer s3cret-token"})
        assert r.status_code == 200


def test_serve_http_prints_its_url_and_answers_there(tmp_path):
    import os
    import socket
    import subprocess
    import sys
    import time

    import httpx

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "TAPAS_HOME": str(tmp_path / "home")}
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp", "serve", "--http", "--port", str(port)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        deadline, line = time.monotonic() + 120, b""
        while time.monotonic() < deadline and b"serving MCP" not in line:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
        url = f"http://127.0.0.1:{port}/mcp"
        assert line.decode().strip() == f"tapas-mcp: serving MCP (streamable HTTP) at {url}", line
        r = httpx.post(url, json=INIT, headers=HEADERS, timeout=30)
        assert r.status_code == 200 and "tapas-mcp" in r.text
    finally:
        proc.terminate()
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert out == b"", out  # the URL goes to stderr; stdout stays empty


def _env(tmp_path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(tmp_path / "home"), "TAPAS_SANDBOX_WORKERS": "1", **extra})
    return env


def test_an_unsafe_http_bind_is_refused_before_the_heavy_imports(tmp_path):
    probe = ("import json, sys\nfrom tapas_mcp.cli import main\n"
             "rc = main(['serve', '--http', '--host', '0.0.0.0'])\n"
             "print(json.dumps([rc, sorted(m for m in sys.modules if m.split('.')[0] in "
             "('mcp', 'mcp_types', 'unified_planning', 'chromadb', 'uvicorn', 'starlette', 'tapas_mcp'))]))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                         env=_env(tmp_path))
    rc, loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert rc == 2 and "refusing to serve HTTP on the non-loopback address 0.0.0.0" in out.stderr, out.stderr
    assert "TAPAS_HTTP_TOKEN" in out.stderr
    assert not [m for m in loaded if not m.startswith("tapas_mcp")], loaded  # no mcp, UP, chromadb, uvicorn
    assert "tapas_mcp.server.app" not in loaded, loaded


def test_a_wildcard_bind_answers_the_names_clients_are_allowed_to_use(settings):
    """Behind 0.0.0.0 no client names the bind address: the machine's name/address must be allowed
    explicitly (setting http_allowed_hosts / --allowed-host); anything else is still 421."""
    from tapas_mcp.config import load_settings

    app = http_app(build_server(settings), "0.0.0.0", 8765, token="t0ken", allowed_hosts=("192.0.2.7", "lab-host"))
    auth = {**HEADERS, "authorization": "Bearer t0ken"}
    with TestClient(app, base_url="http://192.0.2.7:8765") as c:
        assert c.post("/mcp", json=INIT, headers=auth).status_code == 200
        assert c.post("/mcp", json=INIT, headers={**auth, "host": "lab-host:8765"}).status_code == 200
        assert c.post("/mcp", json=INIT, headers={**auth, "host": "0.0.0.0:8765"}).status_code == 421
        assert c.post("/mcp", json=INIT, headers={**auth, "host": "evil.example:8765"}).status_code == 421
        assert c.post("/mcp", json=INIT, headers={**auth, "origin": "http://lab-host:8765"}).status_code == 200
        assert c.post("/mcp", json=INIT, headers=HEADERS).status_code == 401  # the token still guards it
    assert load_settings({"TAPAS_HTTP_ALLOWED_HOSTS": "lab-host, 192.0.2.7"}).http.allowed_hosts == ("lab-host", "192.0.2.7")
    with pytest.raises(ConfigError, match="without a port or scheme"):
        load_settings({"TAPAS_HTTP_ALLOWED_HOSTS": "http://lab-host:80"})
