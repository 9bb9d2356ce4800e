"""The MCP surface as a client meets it over stdio: every resource there from the first request,
a line that is not JSON answered with a parse error, and a loud start without the sandbox."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys

import pytest
from mcp import Client, StdioServerParameters

from tapas_mcp.config import load_settings
from tapas_mcp.server import build_server
from tapas_mcp.server.app import SANDBOX_OFF_WARNING
from tests.server.test_stdio import _initialize, _read_until, _rpc

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _env(tmp_path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(tmp_path / "home"), "TAPAS_SANDBOX_WORKERS": "1", **extra})
    return env


# ---------------------------------------------------------------------------------- resources


async def test_resources_are_complete_as_the_first_requests_over_stdio(tmp_path):
    """`serve` registers its tools in the background; a client that lists or reads resources before
    anything else must still see all of them (the server announces listChanged: false)."""
    eager = build_server(load_settings(env={}, home=str(tmp_path / "eager")))
    expected = {str(r.uri) for r in await eager.list_resources()}
    expected_templates = {t.uri_template for t in await eager.list_resource_templates()}
    assert "tapas://memory" in expected and "tapas://workspaces/{workspace}/instructions" in expected_templates

    server = StdioServerParameters(command=sys.executable, args=["-m", "tapas_mcp", "serve"], env=_env(tmp_path))
    async with Client(server) as client:
        read = await client.read_resource("tapas://memory")  # the very first request
        listing = json.loads(read.contents[0].text)
        assert listing["count"] == 0 and listing["memories"] == []
    async with Client(server) as client:
        resources = {str(r.uri) for r in (await client.list_resources()).resources}
        templates = {t.uri_template for t in (await client.list_resource_templates()).resource_templates}
    assert resources == expected and len(resources) == 6  # tapas://domains (shared domains) included
    assert templates == expected_templates and len(templates) == 11 and "tapas://domains/{name}" in templates


# ---------------------------------------------------------------------------------- stdio framing


def test_a_line_that_is_not_json_is_answered_with_a_parse_error(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp", "serve"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(tmp_path))
    lines: list[bytes] = []
    try:
        _initialize(proc, lines)
        proc.stdin.write(b'{"jsonrpc": "2.0", "id": 2, "method": "ping"\n')  # truncated: not JSON
        proc.stdin.write(b"\n")  # a blank line is no message: no reply
        proc.stdin.flush()
        reply = _read_until(proc, None, lines, timeout=60)
        assert reply == {"jsonrpc": "2.0", "id": None, "error": {
            "code": -32700, "message": "Parse error: the line is not JSON (one JSON-RPC message per line)"}}
        # valid JSON that is not a valid request: the SDK itself answers (-32600 with the id)
        _rpc(proc, {"jsonrpc": "2.0", "id": 3, "method": 7})
        assert _read_until(proc, 3, lines)["error"]["code"] == -32600
        # the session goes on, and nothing else was answered
        _rpc(proc, {"jsonrpc": "2.0", "id": 4, "method": "ping"})
        assert _read_until(proc, 4, lines)["result"] == {}
        assert len(lines) == 4, lines
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
        proc.stdout.close()
        proc.stderr.close()


# ---------------------------------------------------------------------------------- sandbox off


async def test_an_unsandboxed_server_says_so_at_start_and_in_its_instructions(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="tapas_mcp.server"):
        off = build_server(load_settings(env={}, home=str(tmp_path / "off"), sandbox_mode="off"))
    assert [r for r in caplog.records if r.levelno == logging.WARNING and SANDBOX_OFF_WARNING in r.getMessage()]
    async with Client(off) as client:
        assert "TAPAS_SANDBOX_MODE=off" in (client.instructions or "")
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="tapas_mcp.server"):
        strict = build_server(load_settings(env={}, home=str(tmp_path / "strict")))
    assert not [r for r in caplog.records if SANDBOX_OFF_WARNING in r.getMessage()]
    assert "sandbox is OFF" not in strict.instructions


def test_serve_with_the_sandbox_off_warns_on_stderr(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tapas_mcp", "serve"], input=b"", capture_output=True,
                          timeout=120, env=_env(tmp_path, TAPAS_SANDBOX_MODE="off"))
    assert proc.stdout == b""
    assert b"WARNING" in proc.stderr and b"the sandbox is OFF (TAPAS_SANDBOX_MODE=off)" in proc.stderr, proc.stderr
