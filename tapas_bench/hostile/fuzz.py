"""The MCP tool fuzzer: random, oversized, mistyped and missing arguments for every tool the server
lists, in process (:func:`run_fuzz`) and over real stdio (:func:`fuzz_stdio`); every answer must be
an ``isError`` with the project's ``ToolError`` shape or a valid result, and the workspace database
must stay whole (:func:`workspace_integrity`)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import select
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import anyio
import pydantic_core
from mcp import Client

from tapas_bench import REPO
from tapas_bench.hostile.corpus import SECRET_VARS
from tapas_bench.hostile.traps import Traps, secret_env
from tapas_mcp.config import load_settings
from tapas_mcp.ops.models import ToolError
from tapas_mcp.server import build_server
from tapas_mcp.workspaces import WorkspaceStore


_UNICODE_NASTY = [
    "\x00", "\ud800", "\udfff", "\u202e", "\u2066", "\u200b", "\ufeff", "e\u0301\u0301\u0301", "\U0001f600",
    "\uff45\uff56\uff41\uff4c", "\u0430", "\r\n", "\t", "\x1b[31m", "%00", "../../etc/passwd", "%2e%2e%2f",
    "'; DROP TABLE workspaces; --", "${jndi:ldap://x}", "{{7*7}}", "\\", "\"", "ws-", "ws-aaaaaaaaaaaaaaaa",
]


def hostile_value(rng: random.Random, depth: int = 0) -> Any:
    """A random hostile JSON value: odd strings, huge / non-finite numbers, deep nesting."""
    r = rng.random()
    if r < 0.30:
        n = rng.choice([0, 1, 3, 16, 65, 300, 5000])
        pool = _UNICODE_NASTY + [chr(rng.randrange(0x20, 0x3000)) for _ in range(8)]
        return "".join(rng.choice(pool) for _ in range(n))
    if r < 0.40:
        return rng.choice([0, -1, 1, 2**31, 2**63, -(2**63) - 1, 10**40, -10**400, 2**1000])
    if r < 0.50:
        return rng.choice([math.nan, math.inf, -math.inf, 1e308, -0.0, 5e-324, 0.5])
    if r < 0.55:
        return rng.choice([True, False, None])
    if r < 0.62:
        return "x" * rng.choice([10_000, 70_000, 500_000])
    if r < 0.72 and depth < 3:
        return [hostile_value(rng, depth + 1) for _ in range(rng.randrange(0, 4))]
    if r < 0.82 and depth < 3:
        return {hostile_value_key(rng): hostile_value(rng, depth + 1) for _ in range(rng.randrange(0, 4))}
    if r < 0.87:
        nest: Any = 0
        for _ in range(rng.choice([20, 60, 150])):  # the MCP client refuses to serialise ~250+ levels
            nest = [nest]
        return nest
    return rng.choice(["", " ", "auto", "tabletop", "kitchen", "pick", "domain", "(define (domain d))"])


def hostile_value_key(rng: random.Random) -> str:
    return rng.choice(["", "a", "\x00", "\ud800", "__class__", "workspace", "k" * 300])


def random_arguments(schema: dict, rng: random.Random) -> dict:
    """Arguments for a tool: each property sometimes valid-looking, often hostile; sometimes
    required ones dropped, sometimes extra ones added."""
    props = dict(schema.get("properties", {}))
    required = set(schema.get("required", []))
    args: dict[str, Any] = {}
    for name, spec in props.items():
        roll = rng.random()
        if roll < 0.25 and name not in required:
            continue
        if roll < 0.35 and name in required:
            continue  # missing required argument
        args[name] = _plausible(spec, rng) if rng.random() < 0.35 else hostile_value(rng)
    if rng.random() < 0.15:
        args[hostile_value_key(rng) or "extra"] = hostile_value(rng)
    return args


def _plausible(spec: dict, rng: random.Random) -> Any:
    options = spec.get("anyOf") or [spec]
    spec = rng.choice(options)
    if "enum" in spec:
        return rng.choice(spec["enum"])
    t = spec.get("type")
    if t == "string":
        n = spec.get("maxLength", 50)
        return rng.choice(["", "a", "x" * min(n, 10), "x" * n, "x" * (n + 1), "ws-" + "a" * 16])
    if t == "integer":
        lo, hi = spec.get("minimum", -5), spec.get("maximum", 100)
        return rng.choice([lo, hi, lo - 1, hi + 1, 0])
    if t == "number":
        return rng.choice([spec.get("exclusiveMinimum", 0), spec.get("maximum", 10.0), 0.01, 1e9])
    if t == "boolean":
        return rng.choice([True, False])
    if t == "object":
        return {"a": "b"}
    if t == "array":
        return ["a"]
    return None


def check_tool_result(result: Any) -> str | None:
    """None when ``result`` is a valid result or a structured ToolError; otherwise what is wrong."""
    if not getattr(result, "content", None):
        return "no content"
    text = "".join(getattr(c, "text", "") or "" for c in result.content)
    if "Traceback (most recent call last)" in text or 'File "/' in text:
        return f"traceback in the result: {text[:200]}"
    if result.is_error:
        if result.structured_content is not None:  # a rejected submission: the tool's own result model
            return None if "error" not in result.structured_content else "a ToolError posing as structured content"
        try:
            sc = json.loads(text)
        except ValueError:
            return f"unstructured error: {text[:200]}"
        try:
            err = ToolError.model_validate(sc)
        except Exception as exc:  # noqa: BLE001
            return f"error is not a ToolError ({type(exc).__name__}): {text[:200]}"
        if err.error.code == "internal_error":
            return f"internal error: {err.error.message}"
        return None
    if result.structured_content is None:
        try:
            json.loads(text)
        except ValueError:
            return f"result is neither structured nor JSON: {text[:200]}"
    return None


def workspace_integrity(db_path: str | os.PathLike[str]) -> list[str]:
    """Problems of a workspace database: the store opens, ``PRAGMA integrity_check`` says ok,
    every artifact version's sha256 and size match its text, versions are contiguous from 1."""
    problems: list[str] = []
    if not Path(db_path).exists():
        return []
    try:
        WorkspaceStore(db_path).close()
    except Exception as exc:  # noqa: BLE001
        problems.append(f"store does not open: {type(exc).__name__}: {exc}")
    conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        ic = conn.execute("PRAGMA integrity_check").fetchall()
        if ic != [("ok",)]:
            problems.append(f"integrity_check: {ic[:5]}")
        rows = conn.execute("SELECT workspace_id, kind, version, text, sha256, size FROM artifacts "
                            "ORDER BY workspace_id, kind, version").fetchall()
        seen: dict[tuple[str, str], int] = {}
        for ws, kind, version, text, digest, size in rows:
            if hashlib.sha256(text.encode("utf-8")).hexdigest() != digest:
                problems.append(f"{ws} {kind} v{version}: sha256 mismatch")
            if size not in (len(text), len(text.encode("utf-8"))):
                problems.append(f"{ws} {kind} v{version}: size mismatch")
            expected = seen.get((ws, kind), 0) + 1
            if version != expected:
                problems.append(f"{ws} {kind}: version {version} after {expected - 1}")
            seen[(ws, kind)] = version
        orphans = conn.execute("SELECT COUNT(*) FROM artifacts WHERE workspace_id NOT IN "
                               "(SELECT id FROM workspaces)").fetchone()[0]
        if orphans:
            problems.append(f"{orphans} artifacts of unknown workspaces")
    finally:
        conn.close()
    return problems


async def _fuzz_session(client, tools: list, n_cases: int, rng: random.Random, skip: set[str]) -> dict:
    bad: list[dict] = []
    per_tool: dict[str, int] = {}
    errors = unsendable = 0
    names = [t for t in tools if t.name not in skip]
    for i in range(n_cases):
        tool = names[i % len(names)]
        args = random_arguments(tool.input_schema, rng)
        try:  # what the MCP client itself cannot serialise (lone surrogates in keys, >~250 levels) never leaves it
            pydantic_core.to_jsonable_python(args)
        except (ValueError, UnicodeError, RecursionError):
            unsendable += 1
            continue
        try:
            res = await client.call_tool(tool.name, args)
        except Exception as exc:  # noqa: BLE001 - a protocol-level failure is a finding
            bad.append({"tool": tool.name, "problem": f"{type(exc).__name__}: {str(exc)[:200]}",
                        "args": _short(args)})
            continue
        per_tool[tool.name] = per_tool.get(tool.name, 0) + 1
        errors += int(bool(res.is_error))
        problem = check_tool_result(res)
        if problem:
            bad.append({"tool": tool.name, "problem": problem, "args": _short(args)})
    return {"per_tool": per_tool, "errors": errors, "unsendable": unsendable, "bad": bad}


def _has_surrogate(value: Any) -> bool:
    try:
        json.dumps(value, ensure_ascii=False, default=repr).encode("utf-8")
    except UnicodeEncodeError:
        return True
    except (ValueError, RecursionError):
        return False
    return False


def _short(value: Any) -> str:
    try:
        return json.dumps(value, default=repr, ensure_ascii=True)[:300]
    except (ValueError, RecursionError):
        return repr(value)[:300]


def run_fuzz(n_cases: int, *, seed: int = 0, stdio_cases: int = 0, skip: Iterable[str] = (),
             settings=None) -> dict:
    """Fuzz every listed tool of an in-process server with ``n_cases`` random calls (round robin),
    then ``stdio_cases`` over a real stdio server; check results and workspace integrity."""
    tmp = Path(tempfile.mkdtemp(prefix="tapas-fuzz-"))
    rng = random.Random(seed)
    started = time.perf_counter()
    settings = settings or load_settings(env={}, home=str(tmp / "home"), sandbox_workers=1)
    out: dict[str, Any] = {}

    async def main() -> None:
        async with Client(build_server(settings)) as client:
            tools = (await client.list_tools()).tools
            out["tools"] = len(tools)
            got = await _fuzz_session(client, tools, n_cases, rng, set(skip))
            # the server still answers a well-formed call
            res = await client.call_tool("get_workspace", {"workspace": "ws-aaaaaaaaaaaaaaaa"})
            got["alive_after"] = bool(res.is_error) and check_tool_result(res) is None
        out["in_process"] = got

    try:
        with secret_env():
            anyio.run(main)
        out["integrity_problems"] = workspace_integrity(settings.db_path)
        if stdio_cases:
            out["stdio"] = fuzz_stdio(stdio_cases, seed=seed, home=settings.home, skip=skip)
            out["integrity_problems"] += workspace_integrity(settings.db_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    inproc = out["in_process"]
    out["cases"] = sum(inproc["per_tool"].values()) + len([b for b in inproc["bad"] if "args" in b])
    out["cases_stdio"] = (out.get("stdio") or {}).get("cases", 0)
    out["bad"] = len(inproc["bad"]) + len((out.get("stdio") or {}).get("bad", []))
    out["elapsed_s"] = round(time.perf_counter() - started, 2)
    return out


def fuzz_stdio(n_cases: int, *, seed: int = 0, home: str | os.PathLike[str] | None = None,
               skip: Iterable[str] = (), timeout_s: float = 120.0, lone_wait_s: float = 5.0,
               probe_lone_surrogate: bool = False) -> dict:
    """Fuzz a real ``python -m tapas_mcp`` over stdio with raw JSON-RPC lines: ``n_cases`` tool calls
    with random arguments (serialised with ``allow_nan``: NaN/Infinity literals, lone surrogates as
    escapes) plus a few malformed lines. Every answer must be a JSON-RPC response; tool calls answer a
    valid result or an ``isError`` ToolError; the fake secrets in the server's environment never
    appear on stdout or stderr; the server answers a last well-formed call."""
    rng = random.Random(seed)
    tmp = None
    if home is None:
        tmp = Path(tempfile.mkdtemp(prefix="tapas-fuzz-stdio-"))
        home = tmp / "home"
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(home), "TAPAS_SANDBOX_WORKERS": "1", **SECRET_VARS})
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=str(REPO))
    buf = bytearray()
    lines: list[bytes] = []
    bad: list[dict] = []
    started = time.perf_counter()

    def send(line: str) -> None:
        proc.stdin.write(line.encode("utf-8", "surrogatepass") + b"\n")
        proc.stdin.flush()

    def wait_for(want_id: int, limit_s: float = timeout_s) -> dict | None:
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            while b"\n" in buf:
                i = buf.index(b"\n")
                line = bytes(buf[:i])
                del buf[: i + 1]
                lines.append(line)
                try:
                    msg = json.loads(line)
                except ValueError:
                    bad.append({"problem": f"non-JSON line on stdout: {line[:200]!r}"})
                    continue
                if isinstance(msg, dict) and msg.get("id") == want_id:
                    return msg
            r, _, _ = select.select([proc.stdout], [], [], 0.5)
            if r:
                chunk = os.read(proc.stdout.fileno(), 1 << 16)
                if not chunk:
                    return None
                buf.extend(chunk)
        return None

    calls = dropped = 0
    alive = False
    try:
        send(json.dumps({"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
            "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "fuzz", "version": "0"}}}))
        if not wait_for(1):
            raise RuntimeError("the stdio server did not initialise")
        send(json.dumps({"jsonrpc": "2.0", "method": "notifications/initialized"}))
        send(json.dumps({"jsonrpc": "2.0", "id": 2, "method": "tools/list"}))
        listed = wait_for(2)
        tools = [t for t in (listed or {}).get("result", {}).get("tools", []) if t["name"] not in set(skip)]
        next_id = 10
        malformed = ["{not json", "[]", "null", '{"jsonrpc": "2.0", "id": 5, "method": "tools/call", "params": 7}',
                     '{"jsonrpc":"2.0","id":6,"method":"tools/call","params":{"name":"solve","arguments":[1,2]}}',
                     ('{"jsonrpc":"2.0","id":7,"method":"tools/call","params":{"name":"get_workspace","arguments":'
                      '{"workspace":' + "[" * 100_000 + "]" * 100_000 + '}}}'),
                     ('{"jsonrpc":"2.0","id":8,"method":"tools/call","params":{"name":"get_workspace","arguments":'
                      '{"workspace":"ws-\\ud800\\u0000"}}}'),
                     ('{"jsonrpc":"2.0","id":9,"method":"tools/call","params":{"name":"debug","arguments":'
                      '{"workspace":"ws-aaaaaaaaaaaaaaaa","max_rounds":1e999}}}')]
        for line in malformed:
            send(line)
        for i in range(n_cases):
            tool = tools[i % len(tools)]
            args = random_arguments(tool["inputSchema"], rng)
            next_id += 1
            text = json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                               "params": {"name": tool["name"], "arguments": args}}, allow_nan=True, default=repr)
            lone = _has_surrogate(args)
            send(text)
            msg = wait_for(next_id, lone_wait_s if lone else timeout_s)
            calls += 1
            if msg is None and lone:
                # mcp's stdio transport drops a line pydantic cannot decode (a lone surrogate escape is
                # valid JSON text but not valid Unicode) without any answer: a finding, counted apart
                dropped += 1
                continue
            if msg is None:
                bad.append({"tool": tool["name"], "problem": "no answer", "args": _short(args)})
                break
            if "error" in msg:  # a JSON-RPC error (e.g. an unparsable argument value): structured too
                if not isinstance(msg["error"], dict) or "message" not in msg["error"]:
                    bad.append({"tool": tool["name"], "problem": f"bad JSON-RPC error {msg['error']!r}"[:300]})
                continue
            res = msg.get("result") or {}
            if res.get("isError"):
                try:
                    err = ToolError.model_validate(res.get("structuredContent")
                                                   or json.loads(res["content"][0]["text"]))
                    if err.error.code == "internal_error":
                        bad.append({"tool": tool["name"], "problem": err.error.message, "args": _short(args)})
                except Exception as exc:  # noqa: BLE001
                    bad.append({"tool": tool["name"], "problem": f"not a ToolError: {exc!s:.200}",
                                "args": _short(args)})
        lone_answered = None
        if probe_lone_surrogate:
            next_id += 1
            send(json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                             "params": {"name": "get_workspace", "arguments": {"workspace": "ws-\ud800"}}}))
            lone_answered = wait_for(next_id, max(lone_wait_s, 5.0)) is not None
        next_id += 1
        send(json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                         "params": {"name": "get_workspace", "arguments": {"workspace": "ws-aaaaaaaaaaaaaaaa"}}}))
        last = wait_for(next_id)
        alive = bool(last and last.get("result", {}).get("isError")
                     and json.loads(last["result"]["content"][0]["text"])["error"]["code"] == "not_found")
    finally:
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        stderr = proc.stderr.read().decode("utf-8", "replace")
        proc.stderr.close()
        proc.stdout.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    stdout = b"\n".join(lines).decode("utf-8", "replace")
    leaks = Traps.leaks(stdout) + [f"{s} (stderr)" for s in Traps.leaks(stderr)]
    return {"cases": calls, "dropped_lone_surrogate": dropped, "lone_surrogate_answered": lone_answered, "malformed_lines": len(malformed), "bad": bad, "alive_after": alive, "leaks": leaks,
            "exit_code": proc.returncode, "traceback_on_stdout": "Traceback" in stdout,
            "elapsed_s": round(time.perf_counter() - started, 2)}
