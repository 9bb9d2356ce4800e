"""The harness of the reliability scenarios: the real server in a subprocess (:class:`ServerProc`),
raw HTTP and a tiny JSON-RPC session over it, the ``/proc`` process tree, and per-client planning
tasks (blocksworld with the client's own object names; a blocksworld PDDL problem of any size).

* :class:`ServerProc` - the real ``python -m tapas_mcp serve --http`` in a subprocess on 127.0.0.1
  with its own ``--home``; start, wait until it answers, SIGTERM / SIGKILL, its process tree.
* raw HTTP (``http.client``, so Host / Origin / Authorization / body are exactly what we send) and a
  tiny JSON-RPC session over it (SSE ``data:`` lines decoded).
* a ``/proc`` scan for descendants (no psutil), RSS of a pid, and per-client blocksworld code.
"""

from __future__ import annotations

import http.client
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_bench import REPO


__all__ = [
    "INIT_BODY",
    "MCP_HEADERS",
    "REPO",
    "RawSession",
    "ServerProc",
    "bw_domain",
    "bw_goal",
    "bw_init",
    "bw_names",
    "bw_pddl_problem",
    "BW_PDDL_DOMAIN",
    "BW_PDDL_PROBLEM",
    "cmdline",
    "descendants",
    "free_port",
    "pid_alive",
    "raw_request",
    "rss_kb",
    "structured",
    "tree_rss_kb",
    "wait_gone",
]

INIT_BODY = {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
    "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "h6", "version": "0"}}}
MCP_HEADERS = {"accept": "application/json, text/event-stream", "content-type": "application/json"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_env(home: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["TAPAS_HOME"] = str(home)
    env.update(extra or {})
    return env


@dataclass
class ServerProc:
    """``python -m tapas_mcp serve --http`` on 127.0.0.1 (a fresh port unless given)."""

    home: Path
    env_extra: dict[str, str] = field(default_factory=dict)
    args: tuple[str, ...] = ()
    port: int = 0
    token: str | None = None
    proc: subprocess.Popen | None = None
    stderr_path: Path | None = None

    def start(self, timeout: float = 90.0) -> ServerProc:
        self.port = self.port or free_port()
        self.home.mkdir(parents=True, exist_ok=True)
        self.stderr_path = self.home.parent / f"server-{self.port}.stderr"
        cmd = [sys.executable, "-m", "tapas_mcp", "serve", "--http", "--port", str(self.port),
               "--home", str(self.home), *self.args]
        with open(self.stderr_path, "ab") as err:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                         env=server_env(self.home, self.env_extra), cwd=str(REPO))
        self.wait_ready(timeout)
        return self

    def wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}: {self.stderr()[-2000:]}")
            try:
                status, _, _ = raw_request(self.port, "POST", "/mcp", json.dumps(INIT_BODY).encode(),
                                           {**MCP_HEADERS, **self.auth()}, timeout=5)
                if status == 200:
                    return
            except OSError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"server did not answer within {timeout}s: {self.stderr()[-2000:]}")

    def auth(self) -> dict[str, str]:
        return {"authorization": f"Bearer {self.token}"} if self.token else {}

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/mcp"

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stderr(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")
        except (OSError, AttributeError):
            return ""

    def kill9(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(30)

    def stop(self, timeout: float = 20.0) -> int | None:
        if not self.proc or self.proc.poll() is not None:
            return self.proc.returncode if self.proc else None
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(30)

    def __enter__(self) -> ServerProc:  # noqa: PYI034
        return self.start() if self.proc is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# ---------------------------------------------------------------------------------------------
# raw HTTP


def raw_request(port: int, method: str, path: str, body: bytes | None = None, headers: dict[str, str] | None = None,
                *, timeout: float = 60.0, host: str = "127.0.0.1") -> tuple[int, dict[str, str], bytes]:
    """One request on a fresh connection; headers exactly as given (``host`` overrides the Host header)."""
    conn = http.client.HTTPConnection(host, port, timeout=timeout)
    try:
        hdrs = dict(headers or {})
        # exactly one Host header: putrequest adds none (skip_host), ours or the caller's is sent
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        if not any(k.lower() == "host" for k in hdrs):
            conn.putheader("host", f"127.0.0.1:{port}")
        for k, v in hdrs.items():
            conn.putheader(k, v)
        conn.putheader("content-length", str(len(body or b"")))
        conn.endheaders(body or b"")
        resp = conn.getresponse()
        data = resp.read()
        return resp.status, {k.lower(): v for k, v in resp.getheaders()}, data
    finally:
        conn.close()


def _messages(content_type: str, data: bytes) -> list[dict]:
    if "text/event-stream" in content_type:
        out = []
        for line in data.decode("utf-8", "replace").splitlines():
            if line.startswith("data:") and line[5:].strip():
                out.append(json.loads(line[5:]))
        return out
    if not data.strip():
        return []
    msg = json.loads(data)
    return msg if isinstance(msg, list) else [msg]


class RawSession:
    """A handshake-era JSON-RPC session over raw HTTP (session id header kept)."""

    def __init__(self, port: int, headers: dict[str, str] | None = None) -> None:
        self.port = port
        self.headers = {**MCP_HEADERS, **(headers or {})}
        self.session_id: str | None = None
        self._id = 1

    def open(self) -> dict:
        status, hdrs, data = raw_request(self.port, "POST", "/mcp", json.dumps(INIT_BODY).encode(), self.headers)
        assert status == 200, (status, data[:500])
        self.session_id = hdrs.get("mcp-session-id")
        self.notify("notifications/initialized")
        return _messages(hdrs.get("content-type", ""), data)[-1]

    def _hdrs(self) -> dict[str, str]:
        h = dict(self.headers)
        if self.session_id:
            h["mcp-session-id"] = self.session_id
            h["mcp-protocol-version"] = "2025-11-25"
        return h

    def notify(self, method: str, params: dict | None = None) -> int:
        msg = {"jsonrpc": "2.0", "method": method, **({"params": params} if params else {})}
        return raw_request(self.port, "POST", "/mcp", json.dumps(msg).encode(), self._hdrs())[0]

    def call(self, method: str, params: dict | None = None, *, timeout: float = 120.0) -> tuple[int, dict | None]:
        self._id += 1
        msg = {"jsonrpc": "2.0", "id": self._id, "method": method, "params": params or {}}
        status, hdrs, data = raw_request(self.port, "POST", "/mcp", json.dumps(msg).encode(), self._hdrs(),
                                         timeout=timeout)
        if status != 200:
            return status, None
        replies = [m for m in _messages(hdrs.get("content-type", ""), data) if m.get("id") == self._id]
        return status, (replies[-1] if replies else None)

    def tool(self, name: str, arguments: dict, *, timeout: float = 120.0) -> dict:
        status, msg = self.call("tools/call", {"name": name, "arguments": arguments}, timeout=timeout)
        assert status == 200 and msg is not None, (status, msg)
        assert "result" in msg, msg
        return msg["result"]


def structured(result: Any) -> dict:
    """Structured content of an mcp.Client CallToolResult or of a raw JSON-RPC result dict."""
    if isinstance(result, dict):
        return result.get("structuredContent") or json.loads(result["content"][0]["text"])
    if result.structured_content is not None:
        return result.structured_content
    return json.loads(result.content[0].text)


# ---------------------------------------------------------------------------------------------
# processes (/proc, no psutil)


def _ppid_map() -> dict[int, int]:
    out: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        # pid (comm) state ppid ...; comm may contain spaces and parentheses
        rest = stat[stat.rfind(")") + 2:].split()
        if rest and rest[0] != "Z":
            out[int(entry)] = int(rest[1])
    return out


def descendants(pid: int) -> set[int]:
    """Live (non-zombie) descendants of ``pid``."""
    ppids = _ppid_map()
    children: dict[int, list[int]] = {}
    for p, pp in ppids.items():
        children.setdefault(pp, []).append(p)
    seen: set[int] = set()
    todo = list(children.get(pid, []))
    while todo:
        p = todo.pop()
        if p not in seen:
            seen.add(p)
            todo.extend(children.get(p, []))
    return seen


def pid_alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2:].split()[0] != "Z"


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def tree_rss_kb(pid: int) -> int:
    total = 0
    for p in {pid, *descendants(pid)}:
        try:
            total += rss_kb(p)
        except OSError:
            pass
    return total


def wait_gone(pids: set[int], timeout: float) -> set[int]:
    """Wait until none of ``pids`` is alive; return those still alive at the deadline."""
    deadline = time.monotonic() + timeout
    alive = {p for p in pids if pid_alive(p)}
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = {p for p in alive if pid_alive(p)}
    return alive


# ---------------------------------------------------------------------------------------------
# per-client planning tasks (blocksworld with the client's own object names)


BW_DOMAIN = """\
from unified_planning.shortcuts import *

Block = UserType("Block")
on = Fluent("on", BoolType(), x=Block, y=Block)
ontable = Fluent("ontable", BoolType(), x=Block)
clear = Fluent("clear", BoolType(), x=Block)
holding = Fluent("holding", BoolType(), x=Block)
handempty = Fluent("handempty", BoolType())

pickup = InstantaneousAction("pickup", x=Block)
x = pickup.parameter("x")
pickup.add_precondition(clear(x))
pickup.add_precondition(ontable(x))
pickup.add_precondition(handempty)
pickup.add_effect(holding(x), True)
pickup.add_effect(clear(x), False)
pickup.add_effect(ontable(x), False)
pickup.add_effect(handempty, False)

putdown = InstantaneousAction("putdown", x=Block)
x = putdown.parameter("x")
putdown.add_precondition(holding(x))
putdown.add_effect(holding(x), False)
putdown.add_effect(clear(x), True)
putdown.add_effect(ontable(x), True)
putdown.add_effect(handempty, True)

stack = InstantaneousAction("stack", x=Block, y=Block)
x, y = stack.parameter("x"), stack.parameter("y")
stack.add_precondition(holding(x))
stack.add_precondition(clear(y))
stack.add_precondition(Not(Equals(x, y)))
stack.add_effect(holding(x), False)
stack.add_effect(clear(y), False)
stack.add_effect(clear(x), True)
stack.add_effect(handempty, True)
stack.add_effect(on(x, y), True)

unstack = InstantaneousAction("unstack", x=Block, y=Block)
x, y = unstack.parameter("x"), unstack.parameter("y")
unstack.add_precondition(on(x, y))
unstack.add_precondition(clear(x))
unstack.add_precondition(handempty)
unstack.add_effect(holding(x), True)
unstack.add_effect(clear(y), True)
unstack.add_effect(clear(x), False)
unstack.add_effect(handempty, False)
unstack.add_effect(on(x, y), False)

problem = Problem("blocksworld")
for f in (on, ontable, clear, holding, handempty):
    problem.add_fluent(f, default_initial_value=False)
problem.add_actions([pickup, putdown, stack, unstack])
"""


def bw_domain() -> str:
    return BW_DOMAIN


def bw_names(tag: str) -> list[str]:
    return [f"{tag}_b1", f"{tag}_b2", f"{tag}_b3"]


def bw_init(tag: str) -> str:
    b1, b2, b3 = bw_names(tag)
    return (
        f'{b1} = Object("{b1}", Block)\n{b2} = Object("{b2}", Block)\n{b3} = Object("{b3}", Block)\n'
        f"problem.add_objects([{b1}, {b2}, {b3}])\n"
        f"problem.set_initial_value(ontable({b1}), True)\nproblem.set_initial_value(on({b2}, {b1}), True)\n"
        f"problem.set_initial_value(ontable({b3}), True)\nproblem.set_initial_value(clear({b2}), True)\n"
        f"problem.set_initial_value(clear({b3}), True)\nproblem.set_initial_value(handempty, True)\n"
    )


def bw_goal(tag: str) -> str:
    b1, b2, b3 = bw_names(tag)
    return f"problem.add_goal(on({b2}, {b3}))\nproblem.add_goal(on({b1}, {b2}))\n"


BW_PDDL_DOMAIN = """(define (domain bw) (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x) :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action put-down :parameters (?x) :precondition (holding ?x)
    :effect (and (not (holding ?x)) (clear ?x) (handempty) (ontable ?x)))
  (:action stack :parameters (?x ?y) :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y)))
  (:action unstack :parameters (?x ?y) :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (clear ?y) (not (clear ?x)) (not (handempty)) (not (on ?x ?y)))))"""
BW_PDDL_PROBLEM = """(define (problem p) (:domain bw) (:objects a b c)
  (:init (ontable a) (ontable b) (on c a) (clear b) (clear c) (handempty))
  (:goal (and (on a b) (on b c))))"""


def bw_pddl_problem(n: int, seed: int = 0) -> str:
    """A random blocksworld problem with ``n`` blocks (hard for an optimal planner from n ~ 12)."""
    rng = random.Random(seed)
    blocks = [f"b{i}" for i in range(n)]

    def towers() -> list[list[str]]:
        order = blocks[:]
        rng.shuffle(order)
        out: list[list[str]] = []
        for b in order:
            if out and rng.random() < 0.7:
                out[rng.randrange(len(out))].append(b)
            else:
                out.append([b])
        return out

    init, goal = [], []
    for t in towers():
        init.append(f"(ontable {t[0]})")
        init += [f"(on {t[i]} {t[i - 1]})" for i in range(1, len(t))]
        init.append(f"(clear {t[-1]})")
    for t in towers():
        goal += [f"(on {t[i]} {t[i - 1]})" for i in range(1, len(t))]
    return (f"(define (problem bw{n}) (:domain bw) (:objects {' '.join(blocks)})\n (:init (handempty) {' '.join(init)})"
            f"\n (:goal (and {' '.join(goal)})))")
