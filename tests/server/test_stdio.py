"""Over real stdio, nothing but JSON-RPC reaches stdout (UP credits, planners, sandbox included)."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"


def _rpc(proc, msg: dict) -> None:
    proc.stdin.write((json.dumps(msg) + "\n").encode())
    proc.stdin.flush()


def _read_until(proc, want_id: int, lines: list[bytes], timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    buf = b""
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], 0.5)
        if not r:
            continue
        chunk = os.read(proc.stdout.fileno(), 65536)
        if not chunk:
            break
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            lines.append(line)
            msg = json.loads(line)  # every stdout line must be JSON
            if msg.get("id") == want_id:
                return msg
    raise AssertionError(f"no response {want_id}; stdout so far: {lines[-5:]!r} {buf[:500]!r}")


def _initialize(proc, lines: list[bytes]) -> None:
    """The legacy handshake: ``initialize``, its answer, ``notifications/initialized``."""
    _rpc(proc, {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
        "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "t", "version": "0"}}})
    assert "result" in _read_until(proc, 1, lines)
    _rpc(proc, {"jsonrpc": "2.0", "method": "notifications/initialized"})


def test_stdout_carries_only_protocol_messages(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env["TAPAS_HOME"] = str(tmp_path / "home")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tapas_mcp"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, env=env,
    )
    lines: list[bytes] = []
    try:
        _initialize(proc, lines)
        _rpc(proc, {"jsonrpc": "2.0", "id": 2, "method": "tools/list"})
        assert _read_until(proc, 2, lines)["result"]["tools"]
        # classical planner (Fast Downward) ...
        _rpc(proc, {"jsonrpc": "2.0", "id": 3, "method": "tools/call", "params": {
            "name": "solve", "arguments": {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}}})
        res = _read_until(proc, 3, lines)["result"]
        assert res["structuredContent"]["result"]["status"] == "solved"
        # ... sandboxed code and a numeric planner (ENHSP/Tamer)
        ws = None
        for i, (stage, tool) in enumerate((("domain", "generate_domain"), ("initial_state", "generate_initial_state"),
                                           ("goal", "generate_goal"))):
            args = {"code": (DEMO / f"{stage}.py").read_text()}
            if ws:
                args["workspace"] = ws
            _rpc(proc, {"jsonrpc": "2.0", "id": 10 + i, "method": "tools/call",
                        "params": {"name": tool, "arguments": args}})
            out = _read_until(proc, 10 + i, lines)["result"]["structuredContent"]
            assert out["accepted"], out
            ws = out["workspace"]
        _rpc(proc, {"jsonrpc": "2.0", "id": 20, "method": "tools/call",
                    "params": {"name": "solve", "arguments": {"workspace": ws}}})
        res = _read_until(proc, 20, lines)["result"]["structuredContent"]["result"]
        assert res["status"] == "solved" and (res["planner"] in ("enhsp", "tamer") or res["compiled"] == "bounded-integers")
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        rest, err = proc.stdout.read(), proc.stderr.read()
    lines += [ln for ln in rest.split(b"\n") if ln]
    for line in lines:
        msg = json.loads(line)
        assert msg.get("jsonrpc") == "2.0", line[:200]
    assert b"credits" not in b"\n".join(lines).lower()
    assert proc.returncode == 0, err.decode()[-2000:]
