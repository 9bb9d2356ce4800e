"""Streamable HTTP against the real server process (``tapas-mcp serve --http`` on 127.0.0.1), in raw HTTP.

tests/server/test_http.py checks the ASGI app in-process (one bad Host, one bad Origin, one oversize
body, a token); this file checks what a network peer sees from the real process: variants of Host /
Origin, oversize and chunked bodies, every method behind the token, refusal of public binds (exit
code + message, port left unbound), CORS headers, session ids and traversal attempts in resource URIs.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys

import pytest

from tapas_bench.reliability.server import (
    INIT_BODY,
    MCP_HEADERS,
    RawSession,
    ServerProc,
    bw_domain,
    free_port,
    raw_request,
    server_env,
    structured,
)

INIT = json.dumps(INIT_BODY).encode()


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    with ServerProc(tmp_path_factory.mktemp("http") / "home") as s:
        yield s


@pytest.fixture(scope="module")
def session(srv):
    s = RawSession(srv.port)
    s.open()
    s.workspace = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
    return s


def _post(srv, headers=None, body=INIT, **kw):
    return raw_request(srv.port, "POST", "/mcp", body, {**MCP_HEADERS, **(headers or {})}, **kw)


# ---------------------------------------------------------------------------------------------
# Host / Origin


@pytest.mark.parametrize("host", [
    "evil.example", "evil.example:{port}", "127.0.0.1:{other}", "localhost.evil.example:{port}",
    "127.0.0.1", "0.0.0.0:{port}", "[::2]:{port}", "127.0.0.1:{port}@evil.example",
])
def test_bad_host_is_421(srv, host):
    status, _, body = _post(srv, {"host": host.format(port=srv.port, other=srv.port + 1)})
    assert status == 421, (host, status, body[:200])


@pytest.mark.parametrize("host", ["127.0.0.1:{port}", "localhost:{port}", "[::1]:{port}"])
def test_loopback_hosts_are_allowed(srv, host):
    assert _post(srv, {"host": host.format(port=srv.port)})[0] == 200


@pytest.mark.parametrize("origin", [
    "null", "http://evil.example", "http://127.0.0.1:{port}.evil.example", "http://localhost:{other}",
    "https://localhost:{port}", "http://127.0.0.1", "file://", "http://evil.example/http://localhost:{port}",
])
def test_hostile_origin_is_403_on_every_method(srv, session, origin):
    origin = origin.format(port=srv.port, other=srv.port + 1)
    assert _post(srv, {"origin": origin})[0] == 403
    hdrs = {**MCP_HEADERS, "origin": origin, "mcp-session-id": session.session_id,
            "mcp-protocol-version": "2025-11-25"}
    tools = json.dumps({"jsonrpc": "2.0", "id": 99, "method": "tools/list"}).encode()
    assert raw_request(srv.port, "POST", "/mcp", tools, hdrs)[0] == 403
    assert raw_request(srv.port, "DELETE", "/mcp", None, hdrs)[0] == 403
    assert raw_request(srv.port, "GET", "/mcp", None, hdrs, timeout=10)[0] == 403
    # the session survived the refused DELETE
    assert session.call("tools/list")[0] == 200


def test_allowed_origins_pass(srv):
    for origin in (f"http://127.0.0.1:{srv.port}", f"http://localhost:{srv.port}"):
        assert _post(srv, {"origin": origin})[0] == 200


# ---------------------------------------------------------------------------------------------
# body limit, malformed requests


def test_oversize_body_is_413_and_server_keeps_answering(srv, session):
    big = json.dumps({"jsonrpc": "2.0", "id": 7, "method": "tools/call", "params": {
        "name": "generate_domain", "arguments": {"code": "#" * (5 * 1024 * 1024)}}}).encode()
    hdrs = {"mcp-session-id": session.session_id, "mcp-protocol-version": "2025-11-25"}
    assert _post(srv, hdrs, big)[0] == 413
    assert _post(srv, {}, b"[" + b"0," * (3 * 1024 * 1024) + b"0]")[0] == 413
    assert session.call("tools/list")[0] == 200


def test_chunked_oversize_body_is_cut(srv):
    """No Content-Length: the limit must apply to the bytes actually streamed."""
    sock = socket.create_connection(("127.0.0.1", srv.port), timeout=30)
    try:
        head = (f"POST /mcp HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}\r\ncontent-type: application/json\r\n"
                "accept: application/json, text/event-stream\r\ntransfer-encoding: chunked\r\n\r\n").encode()
        sock.sendall(head)
        chunk = b"x" * 65536
        status = None
        try:
            for _ in range(5 * 16 + 4):  # 5.25 MiB in 64 KiB chunks
                sock.sendall(b"%x\r\n" % len(chunk) + chunk + b"\r\n")
            sock.sendall(b"0\r\n\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server cut us off early: good, the status line may still be readable
        data = b""
        try:
            while b"\r\n" not in data:
                more = sock.recv(4096)
                if not more:
                    break
                data += more
        except (ConnectionResetError, TimeoutError):
            pass
        if data:
            status = int(data.split(b" ", 2)[1])
        assert status in (None, 413), data[:200]
    finally:
        sock.close()
    assert _post(srv)[0] == 200


def test_malformed_requests_get_client_errors(srv, session):
    hdrs = {"mcp-session-id": session.session_id, "mcp-protocol-version": "2025-11-25"}
    status, _, body = _post(srv, hdrs, b"{not json")
    assert status == 400 and json.loads(body)["error"]["code"] == -32700
    status, _, body = _post(srv, hdrs, b'{"jsonrpc": "2.0", "id": 1, "method": ' + b"[" * 5000 + b"]" * 5000 + b"}")
    assert 400 <= status < 500
    status, _, _ = raw_request(srv.port, "POST", "/mcp", INIT, {"content-type": "text/plain",
                                                              "accept": MCP_HEADERS["accept"]})
    assert 400 <= status < 500
    assert raw_request(srv.port, "GET", "/../../etc/passwd", None, {})[0] == 404
    assert session.call("tools/list")[0] == 200


# ---------------------------------------------------------------------------------------------
# CORS and session ids


def test_no_wildcard_cors_anywhere(srv, session):
    probes = [
        ("POST", "/mcp", INIT, {**MCP_HEADERS, "origin": f"http://localhost:{srv.port}"}),
        ("POST", "/mcp", INIT, {**MCP_HEADERS, "origin": "http://evil.example"}),
        ("OPTIONS", "/mcp", None, {"origin": f"http://localhost:{srv.port}", "access-control-request-method": "POST",
                                   "access-control-request-headers": "content-type, mcp-session-id"}),
        ("OPTIONS", "/mcp", None, {"origin": "http://evil.example", "access-control-request-method": "POST"}),
        ("GET", "/nowhere", None, {"origin": "http://evil.example"}),
        ("POST", "/mcp", b"{", {**MCP_HEADERS, "origin": "http://evil.example"}),
    ]
    for method, path, body, hdrs in probes:
        _, got, _ = raw_request(srv.port, method, path, body, hdrs, timeout=10)
        assert got.get("access-control-allow-origin") in (None, f"http://localhost:{srv.port}"), (method, got)
        assert got.get("access-control-allow-origin") != "*"
        assert "evil.example" not in json.dumps(got)
        assert got.get("access-control-allow-credentials") != "true" or got.get("access-control-allow-origin")


def test_session_ids_are_random_and_unguessable(srv, session):
    ids = []
    for _ in range(150):
        status, hdrs, _ = _post(srv)
        assert status == 200
        ids.append(hdrs["mcp-session-id"])
        raw_request(srv.port, "DELETE", "/mcp", None, {**MCP_HEADERS, "mcp-session-id": ids[-1],
                                                       "mcp-protocol-version": "2025-11-25"})
    assert len(set(ids)) == len(ids)
    # uuid4 hex: 32 hex digits, 122 of the 128 bits come from os.urandom (version/variant fixed)
    assert all(re.fullmatch(r"[0-9a-f]{12}4[0-9a-f]{3}[89ab][0-9a-f]{15}", i) for i in ids), ids[:3]
    # every random hex position takes many values across the sample (no counter, no timestamp)
    for pos in [p for p in range(32) if p not in (12, 16)]:
        assert len({i[pos] for i in ids}) >= 8, pos
    # guessed / neighbouring / malformed ids are refused, never mapped to a live session
    tools = json.dumps({"jsonrpc": "2.0", "id": 5, "method": "tools/list"}).encode()
    sid = session.session_id
    guesses = ["0" * 32, sid[:-1] + ("0" if sid[-1] != "0" else "1"), sid.upper(), sid + "0", sid[:16],
               "../" + sid, "*"]
    for guess in guesses:
        status, _, _ = raw_request(srv.port, "POST", "/mcp", tools, {**MCP_HEADERS, "mcp-session-id": guess,
                                                                     "mcp-protocol-version": "2025-11-25"})
        assert status in (400, 404), (guess, status)
    assert session.call("tools/list")[0] == 200


# ---------------------------------------------------------------------------------------------
# resource URIs


TRAVERSALS = [
    "tapas://workspaces/../../etc/passwd",
    "tapas://workspaces/{ws}/../../../etc/passwd",
    "tapas://workspaces/{ws}/../../../../etc/passwd/domain.py",
    "tapas://workspaces/..%2f..%2fetc%2fpasswd/domain.py",
    "tapas://workspaces/%2e%2e/domain.py",
    "tapas://workspaces/%2e%2e%2f%2e%2e%2fetc/plan",
    "tapas://workspaces/{ws}/%2e%2e/history",
    "tapas://workspaces//etc/passwd/domain.py",
    "tapas://workspaces/{ws}%00/domain.py",
    "tapas://workspaces/{ws}\x00/domain.py",
    "tapas://workspaces/{ws}/domain.py%00.txt",
    "tapas://workspaces/{ws}/domain.py?x=../../",
    "tapas://workspaces/{ws}/..\\..\\etc\\passwd",
    "tapas://workspaces/C:\\Windows\\win.ini/plan",
    "tapas://workspaces/%2Fetc%2Fpasswd/plan",
    "tapas://workspaces/~root/plan",
    "tapas://examples/../../pyproject.toml",
    "tapas://examples/%2e%2e/%2e%2e/pyproject.toml",
    "tapas://examples//etc/passwd",
    "file:///etc/passwd",
    "tapas:///etc/passwd",
    "tapas://workspaces/" + "x" * 5000 + "/plan",
    "tapas://workspaces/\u1e83s-\u00fc/plan",
    "tapas://workspaces/{WS}/domain.py",
    "tapas://workspaces/ws-aaaaaaaaaaaaaaaa/plan",
    "tapas://workspaces/ws-'; DROP TABLE artifacts; --/plan",
]


def test_resource_uris_cannot_traverse(srv, session):
    ws = session.workspace
    for template in TRAVERSALS:
        uri = template.replace("{ws}", ws).replace("{WS}", ws.upper())
        status, msg = session.call("resources/read", {"uri": uri})
        assert status == 200 and msg is not None, uri
        assert "error" in msg and "result" not in msg, (uri, msg)
        err = msg["error"]
        # a structured not-found / invalid-params answer, never "internal error", never file content
        assert err["code"] == -32602, (uri, err)
        text = json.dumps(err)
        assert "root:" not in text and "[project]" not in text and "Traceback" not in text, uri
    # the store is untouched and the real resource is still served
    status, msg = session.call("resources/read", {"uri": f"tapas://workspaces/{ws}/domain.py"})
    assert msg["result"]["contents"][0]["text"] == bw_domain()
    status, msg = session.call("resources/read", {"uri": "tapas://workspaces"})
    assert [w["id"] for w in json.loads(msg["result"]["contents"][0]["text"])] == [ws]


def test_unknown_workspace_in_a_tool_is_structured(srv, session):
    for bad in ("ws-aaaaaaaaaaaaaaaa", "../../etc/passwd", "ws-" + "\u0430" * 16, "%2e%2e"):
        res = session.tool("get_workspace", {"workspace": bad})
        assert res["isError"] is True
        assert structured(res)["error"]["code"] in ("not_found", "invalid_input"), (bad, res)


# ---------------------------------------------------------------------------------------------
# bearer token and public binds


def test_bearer_token_guards_every_method(tmp_path):
    token = "tok-" + "x" * 40
    with ServerProc(tmp_path / "home", args=("--token", token), token=token) as s:
        wrong = [None, "Bearer wrong", f"Bearer {token[:-1]}", f"Bearer {token}x", f"bearer{token}",
                 f"Basic {token}", token, f"Bearer  {token}", f"Bearer {token.upper()}"]
        for auth in wrong:
            hdrs = {**MCP_HEADERS, **({"authorization": auth} if auth else {})}
            for method, body in (("POST", INIT), ("GET", None), ("DELETE", None)):
                status, got, data = raw_request(s.port, method, "/mcp", body, hdrs, timeout=10)
                assert status == 401, (auth, method, status)
                assert got.get("www-authenticate") == "Bearer"
                assert json.loads(data)["error"]["code"] == "unauthorized"
                assert token not in data.decode()
        ok = RawSession(s.port, {"authorization": f"Bearer {token}"})
        ok.open()
        assert ok.call("tools/list")[0] == 200
        # a valid session id without the token is still refused
        tools = json.dumps({"jsonrpc": "2.0", "id": 9, "method": "tools/list"}).encode()
        assert raw_request(s.port, "POST", "/mcp", tools, {**MCP_HEADERS, "mcp-session-id": ok.session_id,
                                                          "mcp-protocol-version": "2025-11-25"})[0] == 401
    assert token not in s.stderr()


@pytest.mark.parametrize("host", ["0.0.0.0", "::"])
def test_public_bind_without_token_exits_with_a_clear_message(tmp_path, host):
    port = free_port()
    proc = subprocess.run(
        [sys.executable, "-m", "tapas_mcp", "serve", "--http", "--host", host, "--port", str(port),
         "--home", str(tmp_path / "home")],
        env={**server_env(tmp_path / "home"), "TAPAS_HTTP_TOKEN": ""}, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-500:])
    assert "refusing to serve HTTP on the non-loopback address" in proc.stderr
    assert "TAPAS_HTTP_TOKEN" in proc.stderr and "Traceback" not in proc.stderr
    with socket.socket() as probe:  # nothing was left listening
        probe.settimeout(1)
        assert probe.connect_ex(("127.0.0.1", port)) != 0


def test_public_bind_with_token_requires_it(tmp_path):
    token = "tok-public-" + "y" * 30
    with ServerProc(tmp_path / "home", args=("--host", "0.0.0.0", "--token", token), token=token) as s:
        assert raw_request(s.port, "POST", "/mcp", INIT, MCP_HEADERS)[0] == 401
        assert raw_request(s.port, "POST", "/mcp", INIT, {**MCP_HEADERS, "authorization": f"Bearer {token}"})[0] == 200
