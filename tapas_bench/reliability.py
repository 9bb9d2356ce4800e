"""``tapas-mcp bench reliability``: load, crash-restart, provider-fault and soak figures (plus H5's
hostile-input figures when :mod:`tapas_bench.hostile` is present).

Everything here drives the real server as a separate process over streamable HTTP on 127.0.0.1,
the way a client on the network would; the tests in ``tests/reliability`` call the same scenario
functions with smaller parameters and assert on their results. Harness:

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
import re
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


# =============================================================================================
# scenarios (each returns a plain dict of figures; the tests assert on them)


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    v = sorted(values)
    k = min(len(v) - 1, max(0, round(q * (len(v) - 1))))
    return round(v[k], 4)


def latency_table(samples: dict[str, list[float]]) -> dict[str, dict[str, Any]]:
    return {tool: {"n": len(v), "p50_s": _pct(v, 0.5), "p95_s": _pct(v, 0.95), "max_s": round(max(v), 4) if v else None}
            for tool, v in sorted(samples.items())}


def _is_busy(data: dict) -> bool:
    return (data.get("error") or {}).get("code") == "busy"


async def _call_retrying_busy(client: Any, tool: str, args: dict, stats: dict, *, max_tries: int = 200) -> dict:
    """Call ``tool``; a structured ``busy`` answer is counted and retried after a short pause."""
    import anyio

    for _ in range(max_tries):
        t0 = time.perf_counter()
        res = await client.call_tool(tool, args)
        dt = time.perf_counter() - t0
        data = structured(res)
        if res.is_error and _is_busy(data):
            stats["busy"] += 1
            await anyio.sleep(0.2)
            continue
        stats["latency"].setdefault(tool, []).append(dt)
        return {"is_error": bool(res.is_error), **data}
    raise AssertionError(f"{tool}: still busy after {max_tries} tries")


def _words(text: str) -> set[str]:
    import re

    return set(re.findall(r"[A-Za-z0-9_]+", text))


async def _load_client(url: str, tag: str, all_tags: list[str], stats: dict, has_translate: bool) -> dict:
    """formulate (client-authored code) -> solve -> translate_plan (or get_workspace) for one workspace."""
    from mcp import Client

    own = set(bw_names(tag))
    others = {n for t in all_tags if t != tag for n in bw_names(t)}
    problems: list[str] = []
    async with Client(url) as client:
        out = await _call_retrying_busy(client, "generate_domain", {"code": bw_domain(), "reason": tag}, stats)
        ws = out.get("workspace")
        if out["is_error"] or not out.get("accepted"):
            return {"tag": tag, "workspace": ws, "problems": [f"domain: {out}"]}
        for tool, code in (("generate_initial_state", bw_init(tag)), ("generate_goal", bw_goal(tag))):
            out = await _call_retrying_busy(client, tool, {"workspace": ws, "code": code}, stats)
            if out["is_error"] or not out.get("accepted") or out.get("workspace") != ws:
                problems.append(f"{tool}: {str(out)[:300]}")
        out = await _call_retrying_busy(client, "solve", {"workspace": ws}, stats)
        result = out.get("result") or {}
        if out.get("workspace") != ws or result.get("status") != "solved":
            problems.append(f"solve: {str(out)[:300]}")
        args = {a for step in result.get("plan", []) for a in step.get("args", [])}
        if not args or not args <= own:
            problems.append(f"plan of {tag} names objects {sorted(args - own)} that are not its own")
        if not (result.get("validation") or {}).get("valid"):
            problems.append(f"plan of {tag} not validated: {result.get('validation')}")
        if has_translate:
            out = await _call_retrying_busy(client, "translate_plan", {"workspace": ws}, stats)
            if out["is_error"] or out.get("workspace", ws) != ws:
                problems.append(f"translate_plan: {str(out)[:300]}")
            text = json.dumps({k: v for k, v in out.items() if k != "workspace"})
            if not (_words(text) & own):
                problems.append(f"translate_plan of {tag} names none of its objects: {text[:200]}")
        else:
            out = await _call_retrying_busy(client, "get_workspace", {"workspace": ws}, stats)
            text = json.dumps(out)
        leaked = _words(text) & others
        if leaked:
            problems.append(f"{'translate_plan' if has_translate else 'get_workspace'} of {tag} shows {sorted(leaked)}")
        plan_res = await client.read_resource(f"tapas://workspaces/{ws}/plan")
        plan_text = "".join(getattr(c, "text", "") for c in plan_res.contents)
        if not (_words(plan_text) & own) or (_words(plan_text) & others):
            problems.append(f"plan resource of {tag}: {plan_text[:200]!r}")
    return {"tag": tag, "workspace": ws, "problems": problems, "plan_len": len(result.get("plan", []))}


def run_load(workdir: Path, *, clients: int = 20, max_concurrency: int = 8, start_timeout: float = 90.0) -> dict:
    """``clients`` concurrent MCP clients over streamable HTTP, one workspace each."""
    import anyio

    tags = [f"c{i:02d}" for i in range(clients)]
    stats: dict[str, Any] = {"busy": 0, "latency": {}}
    with ServerProc(Path(workdir) / "home", env_extra={"TAPAS_MAX_CONCURRENCY": str(max_concurrency)}) as srv:

        async def main() -> tuple[list[dict], bool]:
            from mcp import Client

            async with Client(srv.url) as c:
                names = {t.name for t in (await c.list_tools()).tools}
            has_translate = "translate_plan" in names
            results: list[dict] = [{} for _ in tags]

            async def one(i: int) -> None:
                try:
                    results[i] = await _load_client(srv.url, tags[i], tags, stats, has_translate)
                except Exception as exc:  # noqa: BLE001 - a client crash is a finding, not a harness error
                    results[i] = {"tag": tags[i], "workspace": None, "problems": [f"client error: {exc!r}"]}

            async with anyio.create_task_group() as tg:
                for i in range(len(tags)):
                    tg.start_soon(one, i)
            return results, has_translate

        t0 = time.perf_counter()
        results, has_translate = anyio.run(main)
        wall = time.perf_counter() - t0
        alive = srv.proc.poll() is None
    workspaces = [r.get("workspace") for r in results]
    return {
        "clients": clients, "max_concurrency": max_concurrency, "wall_s": round(wall, 2),
        "busy_retries": stats["busy"], "translate_tool": "translate_plan" if has_translate else "get_workspace",
        "distinct_workspaces": len({w for w in workspaces if w}),
        "problems": [p for r in results for p in r.get("problems", [])],
        "server_alive": alive, "latency": latency_table(stats["latency"]),
    }


def run_busy(workdir: Path, *, calls: int = 6, hold_s: int = 4) -> dict:
    """max_concurrency=1 and ``calls`` concurrent heavy calls that each hold the slot ~``hold_s``:
    the excess gets a structured ``busy`` error (no queue collapse) and the server keeps answering."""
    import anyio
    from mcp import Client

    env = {"TAPAS_MAX_CONCURRENCY": "1", "TAPAS_SANDBOX_CPU_S": str(hold_s), "TAPAS_SANDBOX_WALL_S": str(hold_s + 2)}
    with ServerProc(Path(workdir) / "home", env_extra=env) as srv:

        async def main() -> dict:
            outcomes: list[dict] = []
            async with Client(srv.url) as c:
                ws = structured(await c.call_tool("generate_domain", {"code": bw_domain()}))["workspace"]

                async def one() -> None:
                    async with Client(srv.url) as ci:
                        t0 = time.perf_counter()
                        res = await ci.call_tool("generate_domain",
                                                 {"workspace": ws, "code": "while True:\n    pass\n"})
                        outcomes.append({"is_error": bool(res.is_error), "data": structured(res),
                                         "s": time.perf_counter() - t0})

                async with anyio.create_task_group() as tg:
                    for _ in range(calls):
                        tg.start_soon(one)
                after = await c.call_tool("get_workspace", {"workspace": ws})
                heavy = await c.call_tool("solve", {"domain_pddl": _BW_PDDL_DOMAIN, "problem_pddl": _BW_PDDL_PROBLEM})
                view = structured(after)
            busy = [o for o in outcomes if o["is_error"] and _is_busy(o["data"])]
            return {
                "calls": calls, "busy": len(busy), "ran": calls - len(busy),
                "busy_error": busy[0]["data"]["error"] if busy else None,
                "busy_answer_s": _pct([o["s"] for o in busy], 0.5),
                "domain_version_after": (view.get("versions") or {}).get("domain"),
                "light_call_ok": not after.is_error,
                "heavy_call_after": (structured(heavy).get("result") or {}).get("status"),
            }

        out = anyio.run(main)
        out["server_alive"] = srv.proc.poll() is None
    return out


_BW_PDDL_DOMAIN = """(define (domain bw) (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x) :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action put-down :parameters (?x) :precondition (holding ?x)
    :effect (and (not (holding ?x)) (clear ?x) (handempty) (ontable ?x)))
  (:action stack :parameters (?x ?y) :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y)))
  (:action unstack :parameters (?x ?y) :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (clear ?y) (not (clear ?x)) (not (handempty)) (not (on ?x ?y)))))"""
_BW_PDDL_PROBLEM = """(define (problem p) (:domain bw) (:objects a b c)
  (:init (ontable a) (ontable b) (on c a) (clear b) (clear c) (handempty))
  (:goal (and (on a b) (on b c))))"""


def bw_pddl_problem(n: int, seed: int = 0) -> str:
    """A random blocksworld problem with ``n`` blocks (hard for an optimal planner from n ~ 12)."""
    import random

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


# ---------------------------------------------------------------------------------------------
# kill -9 during writes


def _db_rows(db: Path, ws: str) -> tuple[list[tuple[int, str, str]], str]:
    import sqlite3

    conn = sqlite3.connect(db, timeout=30)
    try:
        rows = conn.execute("SELECT version, sha256, text FROM artifacts WHERE workspace_id = ? AND kind = 'domain' "
                            "ORDER BY version", (ws,)).fetchall()
        check = conn.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        conn.close()
    return rows, check


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_crash(workdir: Path, *, cycles: int = 6, seed: int = 1, max_kill_after_s: float = 1.5) -> dict:
    """Kill -9 the HTTP server at random moments while a client commits domain versions; after each
    kill check the store (every confirmed version intact, versions contiguous, nothing half-written,
    integrity_check ok), check the server's processes went with it, restart and continue."""
    import random
    import threading

    rng = random.Random(seed)
    home = Path(workdir) / "home"
    confirmed: dict[int, str] = {}
    per_cycle: list[dict] = []
    failures: list[str] = []
    ws: str | None = None
    restart_s: list[float] = []
    srv = ServerProc(home)
    t0 = time.perf_counter()
    srv.start()
    restart_s.append(time.perf_counter() - t0)
    try:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        confirmed[1] = _sha(bw_domain())
        # a world process (pybullet) too: the first kill must not orphan it either
        world_started = not s.tool("reset_world", {"world": "tabletop"}, timeout=120).get("isError")
        world_procs = sum("world" in cmdline(p) for p in descendants(srv.pid))
        for cycle in range(cycles):
            stop = threading.Event()
            sent = [0]
            errors_seen: list[str] = []

            def writer(port: int = srv.port, stop=stop, sent=sent, errors_seen=errors_seen, cycle=cycle) -> None:
                sess = RawSession(port)
                try:
                    sess.open()
                except Exception as exc:  # noqa: BLE001 - the kill may come early
                    errors_seen.append(f"open: {exc!r}")
                    return
                while not stop.is_set():
                    code = bw_domain() + f"\n# cycle {cycle} write {sent[0]} nonce {rng.random()!r}\n"
                    sent[0] += 1
                    try:
                        res = sess.tool("generate_domain", {"workspace": ws, "code": code}, timeout=30)
                    except Exception:  # noqa: BLE001 - the connection dies with the server
                        return
                    data = structured(res)
                    if res.get("isError") or not data.get("accepted"):
                        errors_seen.append(str(data)[:300])
                        continue
                    confirmed[int(data["version"])] = _sha(code)

            th = threading.Thread(target=writer, daemon=True)
            th.start()
            time.sleep(rng.uniform(0.05, max_kill_after_s))
            family = descendants(srv.pid)
            srv.kill9()
            stop.set()
            th.join(30)
            orphans = wait_gone(family, 15)
            rows, check = _db_rows(home / "workspaces.sqlite3", ws)
            versions = [r[0] for r in rows]
            stored = {r[0]: r[1] for r in rows}
            bad_hash = [r[0] for r in rows if _sha(r[2]) != r[1]]
            lost = sorted(v for v, h in confirmed.items() if stored.get(v) != h)
            gaps = versions != list(range(1, len(versions) + 1))
            t1 = time.perf_counter()
            srv = ServerProc(home)
            srv.start()
            restart_s.append(time.perf_counter() - t1)
            s = RawSession(srv.port)
            s.open()
            view = structured(s.tool("get_workspace", {"workspace": ws}))
            current = (view.get("versions") or {}).get("domain")
            row = {"cycle": cycle, "writes_sent": sent[0], "confirmed_total": len(confirmed),
                   "stored_versions": len(versions), "lost": lost, "bad_hash": bad_hash, "gaps": gaps,
                   "integrity": check, "orphans": sorted(orphans), "current_after_restart": current,
                   "write_errors": errors_seen[:3]}
            per_cycle.append(row)
            if lost or bad_hash or gaps or check != "ok" or orphans or current != (versions[-1] if versions else None) \
                    or errors_seen:
                failures.append(json.dumps(row))
    finally:
        srv.stop()
    return {
        "cycles": cycles, "confirmed_versions": len(confirmed), "cycles_with_zero_loss": sum(
            1 for r in per_cycle if not r["lost"] and not r["bad_hash"] and not r["gaps"] and r["integrity"] == "ok"),
        "world_started": world_started, "world_procs_first_kill": world_procs,
        "restart_p50_s": _pct(restart_s, 0.5), "restart_max_s": round(max(restart_s), 2),
        "failures": failures, "per_cycle": per_cycle,
    }


# ---------------------------------------------------------------------------------------------
# LLM provider faults (local fake provider from tests/llm/llm_fakes.py)


def _fakes():
    """tests/llm/llm_fakes.py (a repository checkout is needed for this scenario)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from tests.llm import llm_fakes

    return llm_fakes


FAULT_TIMEOUT_S = 1.0
FAULT_RETRIES = 2


def _good_reply(fk, rec) -> Any:
    system = ""
    msgs = (rec.body or {}).get("messages") or []
    if msgs and msgs[0].get("role") == "system":
        system = msgs[0].get("content") or ""
    if "**Critic**" in system:
        return fk.openai_text('{"score": 0.9, "feedback": "complete and coherent"}')
    tag = os.urandom(6).hex()  # a fresh comment: a new version, not "unchanged"
    return fk.openai_text("Here is the domain.\n```python\n" + bw_domain() + f"\n# llm {tag}\n```\n")


def fault_cases(fk) -> dict[str, Any]:
    """name -> (reply for attempt n (0-based), expected outcome: 'error' or 'ok')."""
    trunc_code = "```python\nfrom unified_planning.shortcuts import *\nBlock = UserType(\"Blo"
    return {
        "read_timeout": (lambda n, rec: fk.Reply(200, {}, delay_s=FAULT_TIMEOUT_S + 3), "error"),
        "http_429_retry_after": (lambda n, rec: fk.openai_error(429, "slow down", headers={"Retry-After": "1"}),
                                 "error"),
        "http_429_then_ok": (lambda n, rec: fk.openai_error(429, "slow down", headers={"Retry-After": "1"})
                             if n == 0 else _good_reply(fk, rec), "ok"),
        "http_500": (lambda n, rec: fk.openai_error(500, "internal"), "error"),
        "http_503_then_ok": (lambda n, rec: fk.openai_error(503, "overloaded") if n < 2 else _good_reply(fk, rec),
                             "ok"),
        "malformed_json": (lambda n, rec: fk.Reply(200, '{"choices": [{"message": {"content": "x"'), "error"),
        "not_json_html": (lambda n, rec: fk.Reply(200, "<html>gateway</html>", headers={}), "error"),
        "empty_body": (lambda n, rec: fk.Reply(200, ""), "error"),
        "truncated_tool_call": (lambda n, rec: fk.openai_tools([("c1", "submit", '{"code": "from unified_pla')],
                                                              finish="length"), "error"),
        "truncated_text": (lambda n, rec: fk.openai_text(trunc_code, finish="length"), "error"),
        "never_ends": (lambda n, rec: fk.Reply(200, None, trickle_s=60), "error"),
    }


def run_faults(workdir: Path, *, only: list[str] | None = None) -> dict:
    """generate_domain(description=...) in LLM mode against a faulty fake provider: bounded attempts
    (counted at the fake), a structured error, and the workspace still at its last good version."""
    import threading

    fk = _fakes()
    fake = fk.FakeServer()
    cases = fault_cases(fk)
    names = only or list(cases)
    env = {"TAPAS_LLM_PROVIDER": "openai", "TAPAS_LLM_BASE_URL": fake.url + "/v1", "TAPAS_LLM_MODEL": "m1",
           "TAPAS_LLM_API_KEY": fk.SECRET, "TAPAS_LLM_TIMEOUT_S": str(FAULT_TIMEOUT_S),
           "TAPAS_LLM_MAX_RETRIES": str(FAULT_RETRIES), "TAPAS_LLM_RETRY_MAX_WAIT_S": "10"}
    rows: list[dict] = []
    try:
        with ServerProc(Path(workdir) / "home", env_extra=env) as srv:
            s = RawSession(srv.port)
            s.open()
            ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
            last_good = 1
            for name in names:
                reply_for, expect = cases[name]
                counter = {"n": 0, "times": []}
                lock = threading.Lock()

                def answer(rec, reply_for=reply_for, counter=counter, lock=lock):
                    with lock:
                        n = counter["n"]
                        counter["n"] += 1
                        counter["times"].append(time.monotonic())
                    return reply_for(n, rec)

                fake.replies.clear()
                fake.queue(*[answer] * 100)
                t0 = time.perf_counter()
                res = s.tool("generate_domain", {"workspace": ws, "reason": name,
                                                 "description": f"blocks world, case {name}"}, timeout=180)
                dt = time.perf_counter() - t0
                data = structured(res)
                view = structured(s.tool("get_workspace", {"workspace": ws}))
                version = (view.get("versions") or {}).get("domain")
                ok = bool(not res.get("isError") and data.get("accepted"))
                new_version = ok and int(data["version"]) == last_good + 1
                if ok:
                    last_good = int(data["version"])
                gaps = [round(b - a, 2) for a, b in zip(counter["times"], counter["times"][1:])]
                code = (data.get("error") or {}).get("code")
                if not ok and not code:  # a result that was not accepted: its own status says why
                    code = data.get("status") or ("not_accepted" if data.get("accepted") is False else None)
                rows.append({
                    "case": name, "expected": expect, "outcome": "ok" if ok else "error", "code": code,
                    "message": ((data.get("error") or {}).get("message") or "")[:200],
                    "provider_requests": counter["n"], "gaps_s": gaps, "seconds": round(dt, 2),
                    "domain_version": version, "last_good": last_good, "new_version": new_version,
                    "key_leaked": fk.SECRET in json.dumps(res),
                    "survived": (ok == (expect == "ok")) and version == last_good and fk.SECRET not in json.dumps(res),
                })
            alive = srv.proc.poll() is None
            leaked_in_log = fk.SECRET in srv.stderr()
    finally:
        fake.close()
    return {"cases": len(rows), "survived": sum(r["survived"] for r in rows), "server_alive": alive,
            "key_in_server_log": leaked_in_log, "rows": rows,
            "max_retries": FAULT_RETRIES, "timeout_s": FAULT_TIMEOUT_S}


class _BlackHole:
    """A listening socket whose accept queue is full: new connections hang in SYN (connect timeout)."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(0)
        self.port = self.sock.getsockname()[1]
        self.fillers = []
        for _ in range(3):
            c = socket.socket()
            c.setblocking(False)
            try:
                c.connect(("127.0.0.1", self.port))
            except BlockingIOError:
                pass
            self.fillers.append(c)
        time.sleep(0.2)

    def close(self) -> None:
        for c in self.fillers:
            c.close()
        self.sock.close()


def run_connect_faults(workdir: Path, *, cases: tuple[str, ...] = ("connect_timeout", "connect_refused")) -> dict:
    """The provider address does not answer (full accept queue) or refuses (closed port)."""
    import re

    rows = []
    for name in cases:
        hole = _BlackHole() if name == "connect_timeout" else None
        port = hole.port if hole else free_port()  # free_port(): nothing listens there
        env = {"TAPAS_LLM_PROVIDER": "openai", "TAPAS_LLM_BASE_URL": f"http://127.0.0.1:{port}/v1",
               "TAPAS_LLM_MODEL": "m1", "TAPAS_LLM_API_KEY": "sk-test-connect-0000",
               "TAPAS_LLM_TIMEOUT_S": str(FAULT_TIMEOUT_S), "TAPAS_LLM_MAX_RETRIES": str(FAULT_RETRIES),
               "TAPAS_LLM_RETRY_MAX_WAIT_S": "10"}
        try:
            with ServerProc(Path(workdir) / name / "home", env_extra=env) as srv:
                s = RawSession(srv.port)
                s.open()
                ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
                t0 = time.perf_counter()
                res = s.tool("generate_domain", {"workspace": ws, "description": "blocks"}, timeout=180)
                dt = time.perf_counter() - t0
                data = structured(res)
                version = (structured(s.tool("get_workspace", {"workspace": ws})).get("versions") or {}).get("domain")
                err = data.get("error") or {}
                m = re.search(r"after (\d+) attempt", err.get("message") or "")
                rows.append({"case": name, "expected": "error", "outcome": "error" if res.get("isError") else "ok",
                             "code": err.get("code"), "message": (err.get("message") or "")[:200],
                             "provider_requests": int(m.group(1)) if m else None, "seconds": round(dt, 2),
                             "domain_version": version, "last_good": 1,
                             "survived": bool(res.get("isError")) and version == 1 and srv.proc.poll() is None})
        finally:
            if hole:
                hole.close()
    return {"cases": len(rows), "survived": sum(r["survived"] for r in rows), "rows": rows}


# ---------------------------------------------------------------------------------------------
# cancellation and soak

LOOP_CODE = "while True:\n    pass\n"
_LONG = {"TAPAS_SANDBOX_CPU_S": "120", "TAPAS_SANDBOX_WALL_S": "120"}  # only a cancel can end a job early


def _ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rfind(")") + 2:].split()[1])


def job_processes(srv: ServerProc, before: set[int]) -> set[int]:
    """Descendants that appeared since ``before`` and are not direct children of the server
    (a restarted zygote or a world process is a child; sandbox jobs and planners are grandchildren)."""
    return {p for p in descendants(srv.pid) - before if _ppid(p) != srv.pid}


def _wait_jobs(srv: ServerProc, before: set[int], timeout: float = 20.0, want: str | None = None) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = job_processes(srv, before)
        if jobs and (want is None or any(want in cmdline(p) for p in jobs)):
            time.sleep(0.2)
            return job_processes(srv, before)
        time.sleep(0.05)
    return set()


def _hard_solve_args() -> dict:
    return {"domain_pddl": _BW_PDDL_DOMAIN, "problem_pddl": bw_pddl_problem(18, seed=3),
            "planner": "fast-downward-opt", "timeout_s": 300}


def _cancel_raw(srv: ServerProc, how: str, tool: str, args: dict, want: str | None) -> dict:
    import threading

    before = descendants(srv.pid)
    sess = RawSession(srv.port)
    sess.open()
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["reply"] = sess.call("tools/call", {"name": tool, "arguments": args}, timeout=200)
        except Exception as exc:  # noqa: BLE001 - recorded
            box["exc"] = repr(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    jobs = _wait_jobs(srv, before, want=want)
    t0 = time.monotonic()
    if how == "notifications/cancelled":
        sess.notify("notifications/cancelled", {"requestId": sess._id, "reason": "test"})
    else:  # DELETE the session
        raw_request(srv.port, "DELETE", "/mcp", None, sess._hdrs())
    left = wait_gone(jobs, 15)
    gone_s = time.monotonic() - t0
    th.join(30)
    return {"jobs": len(jobs), "left": sorted(left), "gone_s": round(gone_s, 2),
            "reply": str(box.get("reply") or box.get("exc"))[:160]}


def _cancel_client(srv: ServerProc, mode: str, tool: str, args: dict, want: str | None) -> dict:
    import anyio
    from mcp import Client

    async def main() -> dict:
        before = descendants(srv.pid)
        async with Client(srv.url, mode=mode) as c:
            await c.list_tools()
            found: dict[str, Any] = {}

            async def watch(scope: anyio.CancelScope) -> None:
                found["jobs"] = await anyio.to_thread.run_sync(lambda: _wait_jobs(srv, before, want=want))
                scope.cancel()

            with anyio.CancelScope() as scope:
                async with anyio.create_task_group() as tg:
                    tg.start_soon(watch, scope)
                    await c.call_tool(tool, args)
            t0 = time.monotonic()
            left = await anyio.to_thread.run_sync(lambda: wait_gone(found.get("jobs", set()), 15))
            gone_s = time.monotonic() - t0
            alive = bool((await c.list_tools()).tools)  # the same client session still works
        return {"jobs": len(found.get("jobs", ())), "left": sorted(left), "gone_s": round(gone_s, 2),
                "client_alive": alive}

    return anyio.run(main)


def _cancel_by_client_death(srv: ServerProc, tool: str, args: dict, want: str | None) -> dict:
    code = ("import anyio, json, sys\nfrom mcp import Client\n"
            "async def m():\n"
            f"    async with Client({srv.url!r}) as c:\n"
            f"        await c.call_tool({tool!r}, json.loads(sys.argv[1]))\n"
            "anyio.run(m)\n")
    before = descendants(srv.pid)
    proc = subprocess.Popen([sys.executable, "-c", code, json.dumps(args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=server_env(srv.home))
    try:
        jobs = _wait_jobs(srv, before, want=want)
    finally:
        proc.kill()
        proc.wait(30)
    t0 = time.monotonic()
    left = wait_gone(jobs, 15)
    return {"jobs": len(jobs), "left": sorted(left), "gone_s": round(time.monotonic() - t0, 2)}


def run_cancel(workdir: Path, *, cases: list[str] | None = None) -> dict:
    """A call that starts a sandbox job (an endless loop) or a planner (optimal search on a hard
    problem) is cancelled in every way a client can: its jobs must be gone promptly, far inside the
    120 s limits the server was given."""
    rows: list[dict] = []
    with ServerProc(Path(workdir) / "home", env_extra=_LONG) as srv:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        loop = ("generate_domain", {"workspace": ws, "code": LOOP_CODE}, None)
        plan = ("solve", _hard_solve_args(), "downward")
        table = {
            "sandbox/notifications-cancelled": lambda: _cancel_raw(srv, "notifications/cancelled", *loop),
            "sandbox/session-delete": lambda: _cancel_raw(srv, "delete", *loop),
            "sandbox/client-cancel-2026": lambda: _cancel_client(srv, "auto", *loop),
            "sandbox/client-cancel-legacy": lambda: _cancel_client(srv, "legacy", *loop),
            "sandbox/client-killed": lambda: _cancel_by_client_death(srv, *loop),
            "planner/notifications-cancelled": lambda: _cancel_raw(srv, "notifications/cancelled", *plan),
            "planner/client-cancel-2026": lambda: _cancel_client(srv, "auto", *plan),
            "planner/client-killed": lambda: _cancel_by_client_death(srv, *plan),
        }
        for name in cases or list(table):
            row = {"case": name, **table[name]()}
            row["ok"] = row["jobs"] > 0 and not row["left"]
            rows.append(row)
        after = structured(s.tool("get_workspace", {"workspace": ws}))
        version = (after.get("versions") or {}).get("domain")
        alive = srv.proc.poll() is None
    return {"cases": len(rows), "stopped": sum(r["ok"] for r in rows), "rows": rows,
            "domain_version_after": version, "server_alive": alive}


def _files(root: Path) -> set[str]:
    out: set[str] = set()
    if root.is_dir():
        for p in root.rglob("*"):
            out.add(str(p.relative_to(root)) + ("/" if p.is_dir() else ""))
    return out


_DB_FILES = re.compile(r"^workspaces\.sqlite3(-wal|-shm|-journal)?$")


def run_soak(workdir: Path, *, duration_s: float = 60.0, clients: int = 3, seed: int = 5) -> dict:
    """Mixed calls from ``clients`` concurrent MCP clients for ``duration_s``: full pipelines, PDDL
    solves, plan validation, reads, bad input, cancelled sandbox and planner calls. Before and after
    (once idle): server RSS, process tree, files in the home and in the server's TMPDIR."""
    import random

    import anyio
    from mcp import Client

    workdir = Path(workdir)
    tmp = workdir / "tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    env = {**_LONG, "TMPDIR": str(tmp), "TAPAS_MAX_CONCURRENCY": "6"}
    counts: dict[str, int] = {}
    latency: dict[str, list[float]] = {}
    unexpected: list[str] = []
    rss_samples: list[int] = []
    srv = ServerProc(workdir / "home", env_extra=env)
    srv.start()
    try:

        async def pipeline(c: Any, tag: str) -> str:
            ws = structured(await c.call_tool("generate_domain", {"code": bw_domain()}))["workspace"]
            await c.call_tool("generate_initial_state", {"workspace": ws, "code": bw_init(tag)})
            await c.call_tool("generate_goal", {"workspace": ws, "code": bw_goal(tag)})
            res = structured(await c.call_tool("solve", {"workspace": ws}))
            if (res.get("result") or {}).get("status") != "solved":
                unexpected.append(f"pipeline {tag}: {str(res)[:200]}")
            return ws

        async def cancelled(c: Any, tool: str, args: dict, after: float) -> None:
            with anyio.move_on_after(after):
                await c.call_tool(tool, args)

        async def one_op(c: Any, rng: random.Random, op: str, i: int, tag: str, state: dict) -> None:
            if op == "pipeline":
                state["ws"] = await pipeline(c, f"{tag}i{i}")
                return
            ws = state.get("ws")
            if op == "solve_pddl":
                res = await c.call_tool("solve", {"domain_pddl": _BW_PDDL_DOMAIN, "problem_pddl": _BW_PDDL_PROBLEM})
            elif op == "validate":
                res = await c.call_tool("validate_plan", {"workspace": ws, "plan": "(pickup x)\n"})
            elif op == "read":
                await c.read_resource(f"tapas://workspaces/{ws}/history")
                await c.read_resource(f"tapas://workspaces/{ws}/plan")
                res = await c.call_tool("get_workspace", {"workspace": ws})
            elif op == "bad_input":
                res = await c.call_tool("solve", {"workspace": ws, "planner": "nope", "bogus": 1})
                if not res.is_error:
                    unexpected.append("bad input accepted")
                res = await c.call_tool("get_workspace", {"workspace": "ws-" + "z" * 16})
                if not res.is_error:
                    unexpected.append("unknown workspace accepted")
                return
            elif op == "bad_code":
                res = await c.call_tool("generate_domain", {"code": "import os\nos.system('id')\n"})
                if structured(res).get("accepted"):
                    unexpected.append("hostile code accepted")
                return
            elif op == "cancel_sandbox":
                await cancelled(c, "generate_domain", {"workspace": ws, "code": LOOP_CODE}, rng.uniform(0.2, 1.0))
                return
            elif op == "cancel_planner":
                await cancelled(c, "solve", _hard_solve_args(), rng.uniform(0.5, 2.0))
                return
            else:  # pragma: no cover
                raise ValueError(op)
            data = structured(res)
            if res.is_error and (data.get("error") or {}).get("code") in ("internal_error", None):
                unexpected.append(f"{op}: {str(data)[:200]}")

        ops = ["pipeline", "solve_pddl", "validate", "read", "bad_input", "bad_code", "cancel_sandbox", "read",
               "cancel_planner", "validate"]

        async def client_loop(k: int, until: float) -> None:
            rng = random.Random(seed * 100 + k)
            state: dict[str, Any] = {}
            async with Client(srv.url) as c:
                state["ws"] = await pipeline(c, f"s{k}w")
                i = 0
                while time.monotonic() < until:
                    op = ops[i % len(ops)] if i < len(ops) else rng.choice(ops)
                    t_op = time.perf_counter()
                    try:
                        await one_op(c, rng, op, i, f"s{k}", state)
                    except Exception as exc:  # noqa: BLE001 - a transport error is a finding
                        unexpected.append(f"{op}: {exc!r}")
                    latency.setdefault(op, []).append(time.perf_counter() - t_op)
                    counts[op] = counts.get(op, 0) + 1
                    i += 1

        async def sampler(until: float) -> None:
            while time.monotonic() < until:
                rss_samples.append(rss_kb(srv.pid))
                await anyio.sleep(2.0)

        async def warm() -> None:
            async with Client(srv.url) as c:
                await c.call_tool("reset_world", {"world": "tabletop"})  # SIGTERM at the end must take it down
                await pipeline(c, "warm")
                await c.call_tool("solve", {"domain_pddl": _BW_PDDL_DOMAIN, "problem_pddl": _BW_PDDL_PROBLEM})

        anyio.run(warm)
        time.sleep(1.0)
        base = {"rss_kb": rss_kb(srv.pid), "tree_rss_kb": tree_rss_kb(srv.pid),
                "procs": descendants(srv.pid), "tmp": _files(tmp), "home": _files(srv.home)}

        async def main() -> None:
            until = time.monotonic() + duration_s
            async with anyio.create_task_group() as tg:
                tg.start_soon(sampler, until)
                for k in range(clients):
                    tg.start_soon(client_loop, k, until)

        t0 = time.perf_counter()
        anyio.run(main)
        wall = time.perf_counter() - t0
        # idle: every job of a finished or cancelled call must be gone
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and job_processes(srv, base["procs"]):
            time.sleep(0.2)
        leaked_jobs = sorted(job_processes(srv, base["procs"]))
        end = {"rss_kb": rss_kb(srv.pid), "tree_rss_kb": tree_rss_kb(srv.pid), "procs": descendants(srv.pid),
               "tmp": _files(tmp), "home": _files(srv.home)}
        alive = srv.proc.poll() is None
        family = descendants(srv.pid)
    finally:
        rc = srv.stop()
    after_stop = sorted(wait_gone(family, 20))
    new_home = sorted(f for f in end["home"] - base["home"] if not _DB_FILES.match(f))
    return {
        "duration_s": round(wall, 1), "clients": clients, "calls": sum(counts.values()), "ops": counts,
        "latency": latency_table(latency),
        "unexpected": unexpected[:20], "unexpected_count": len(unexpected), "server_alive": alive,
        "rss_start_mb": round(base["rss_kb"] / 1024, 1), "rss_end_mb": round(end["rss_kb"] / 1024, 1),
        "rss_max_mb": round(max(rss_samples or [0]) / 1024, 1),
        "rss_growth_mb": round((end["rss_kb"] - base["rss_kb"]) / 1024, 1),
        "tree_rss_start_mb": round(base["tree_rss_kb"] / 1024, 1), "tree_rss_end_mb": round(end["tree_rss_kb"] / 1024, 1),
        "procs_start": len(base["procs"]), "procs_end": len(end["procs"]), "leaked_jobs": leaked_jobs,
        "tmp_files_start": len(base["tmp"]), "tmp_files_end": len(end["tmp"]),
        "tmp_leaked": sorted(end["tmp"] - base["tmp"])[:20], "home_new_files": new_home[:20],
        "stop_rc": rc, "procs_after_stop": after_stop,
    }


def run_cancel_queued(workdir: Path) -> dict:
    """One sandbox worker: call A runs an endless loop, call B waits for the worker and is cancelled
    while it waits, then A is cancelled. B's job must not run on once the worker frees up (its cancel
    reaches the zygote right behind the job), and a normal call afterwards must not wait for it."""
    import threading

    with ServerProc(Path(workdir) / "home", env_extra={**_LONG, "TAPAS_SANDBOX_WORKERS": "1"}) as srv:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        before = descendants(srv.pid)
        sessions = [RawSession(srv.port), RawSession(srv.port)]
        threads = []
        for sess in sessions:
            sess.open()
            th = threading.Thread(target=lambda sess=sess: sess.call(
                "tools/call", {"name": "generate_domain", "arguments": {"workspace": ws, "code": LOOP_CODE}},
                timeout=200), daemon=True)
            threads.append(th)
        threads[0].start()
        first = _wait_jobs(srv, before)
        threads[1].start()
        time.sleep(1.0)  # B is now waiting for the only worker
        sessions[1].notify("notifications/cancelled", {"requestId": sessions[1]._id, "reason": "queued"})
        time.sleep(0.5)
        sessions[0].notify("notifications/cancelled", {"requestId": sessions[0]._id, "reason": "running"})
        gone_first = not wait_gone(first, 15)
        time.sleep(2.0)
        lingering = sorted(job_processes(srv, before))
        t0 = time.perf_counter()
        res = s.tool("generate_domain", {"workspace": ws, "code": bw_domain() + "\n# after the cancels\n"},
                     timeout=200)
        next_call_s = time.perf_counter() - t0
        for th in threads:
            th.join(5)
        return {"first_job_gone": gone_first, "lingering_jobs": lingering, "next_call_s": round(next_call_s, 2),
                "next_call_ok": bool(structured(res).get("accepted"))}


# =============================================================================================
# the benchmark

SECTIONS = ("hostile", "load", "busy", "crash", "faults", "cancel", "soak")


def _hostile(fuzz: int, stdio: int) -> dict:
    try:
        from tapas_bench import hostile
    except ImportError:
        return {"skipped": "tapas_bench.hostile is not available"}
    out: dict[str, Any] = {"payloads": hostile.run_payloads()}
    if fuzz:
        out["fuzz"] = hostile.run_fuzz(fuzz, stdio_cases=stdio)
    return out


def summary_lines(fig: dict) -> list[str]:
    """The figures as short lines (printed and put into the Markdown report)."""
    lines: list[str] = []
    m = fig.get("machine", {})
    lines.append(f"machine: {m.get('cpus')} CPUs ({m.get('cpu', '?')}), load average at start "
                 f"{fig.get('loadavg_start')}, at end {fig.get('loadavg_end')}")
    h = fig.get("hostile")
    if h and "skipped" not in h:
        p = h["payloads"]
        lines.append(f"hostile payloads: {p['payloads']} payloads in {p['classes']} classes, {p['runs']} runs, "
                     f"{p['contained']} contained, {len(p['not_contained'])} not contained "
                     f"({len(p.get('known_findings', []))} known findings)")
        if "fuzz" in h:
            f = h["fuzz"]
            lines.append(f"fuzz: {f['cases']} cases in-process + {f.get('cases_stdio', 0)} over stdio, {f['tools']} "
                         f"tools, {f['bad']} bad answers, {len(f['integrity_problems'])} integrity problems")
    elif h:
        lines.append(f"hostile: skipped ({h['skipped']})")
    if "load" in fig:
        lo = fig["load"]
        lines.append(f"load: {lo['clients']} concurrent MCP clients over streamable HTTP (max_concurrency "
                     f"{lo['max_concurrency']}), {lo['distinct_workspaces']} workspaces, {len(lo['problems'])} "
                     f"crossings/problems, {lo['busy_retries']} busy answers retried, wall {lo['wall_s']} s")
        for tool, row in lo["latency"].items():
            lines.append(f"  {tool:24} n={row['n']:3}  p50 {row['p50_s']:.3f} s  p95 {row['p95_s']:.3f} s  "
                         f"max {row['max_s']:.3f} s")
    if "busy" in fig:
        b = fig["busy"]
        lines.append(f"busy: max_concurrency 1, {b['calls']} concurrent heavy calls -> {b['ran']} ran, {b['busy']} "
                     f"answered 'busy' (p50 after {b['busy_answer_s']} s); afterwards light call ok="
                     f"{b['light_call_ok']}, heavy call {b['heavy_call_after']}")
    if "crash" in fig:
        c = fig["crash"]
        lines.append(f"crash-restart: {c['cycles']} kill -9 cycles mid-write, {c['cycles_with_zero_loss']} with zero "
                     f"loss, {c['confirmed_versions']} confirmed versions all intact, {len(c['failures'])} failures, "
                     f"restart p50 {c['restart_p50_s']} s")
        for r in (c.get("world_exit") or {}).get("rows", []):
            lines.append(f"  world process after {r['how']}: {r['world_procs']} started, {len(r['left'])} left "
                         f"(gone in {r['gone_s']} s)")
    if "faults" in fig:
        f = fig["faults"]
        lines.append(f"provider faults: {f['survived']}/{f['cases']} cases survived (bounded retries, structured "
                     f"error, workspace at its last good version)")
        for r in f["rows"]:
            lines.append(f"  {r['case']:22} -> {r['outcome']:5} {r['code']!s:18} requests={r['provider_requests']} "
                         f"{r['seconds']} s")
    if "cancel" in fig:
        c = fig["cancel"]
        lines.append(f"cancel: {c['stopped']}/{c['cases']} ways of cancelling stopped the job processes")
        for r in c["rows"]:
            lines.append(f"  {r['case']:34} jobs={r['jobs']} left={len(r['left'])} gone in {r['gone_s']} s")
        q = c.get("queued")
        if q:
            lines.append(f"  cancelled while queued: lingering jobs {len(q['lingering_jobs'])}, next call "
                         f"{q['next_call_s']} s")
    if "soak" in fig:
        s = fig["soak"]
        lines.append(f"soak: {s['duration_s']} s, {s['clients']} clients, {s['calls']} mixed calls, "
                     f"{s['unexpected_count']} unexpected answers; leaked jobs {len(s['leaked_jobs'])}, temp files "
                     f"{len(s['tmp_leaked'])}, home files {len(s['home_new_files'])}; server RSS {s['rss_start_mb']} "
                     f"-> {s['rss_end_mb']} MB (max {s['rss_max_mb']}), process tree {s['tree_rss_start_mb']} -> "
                     f"{s['tree_rss_end_mb']} MB; processes after SIGTERM {len(s['procs_after_stop'])}")
    return lines


def _clean(fig: dict) -> bool:
    ok = True
    h = fig.get("hostile") or {}
    if "payloads" in h:
        ok &= all(o.get("xfail") for o in h["payloads"]["not_contained"])
    if "fuzz" in h:
        ok &= h["fuzz"]["bad"] == 0 and not h["fuzz"]["integrity_problems"]
    if "load" in fig:
        ok &= not fig["load"]["problems"] and fig["load"]["server_alive"]
    if "busy" in fig:
        ok &= fig["busy"]["busy"] >= 1 and fig["busy"]["server_alive"]
    if "crash" in fig:
        ok &= not fig["crash"]["failures"] and fig["crash"].get("world_exit", {}).get("ok", True)
    if "faults" in fig:
        ok &= fig["faults"]["survived"] == fig["faults"]["cases"]
    if "cancel" in fig:
        ok &= fig["cancel"]["stopped"] == fig["cancel"]["cases"] and not fig["cancel"]["queued"]["lingering_jobs"]
    if "soak" in fig:
        s = fig["soak"]
        ok &= not (s["unexpected_count"] or s["leaked_jobs"] or s["tmp_leaked"] or s["home_new_files"]
                   or s["procs_after_stop"])
    return bool(ok)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import tempfile

    from tapas_mcp.bench.common import (
        atomic_write_json,
        atomic_write_text,
        machine_info,
    )

    ap = argparse.ArgumentParser(
        prog="tapas-mcp bench reliability",
        description="Reliability figures against the real server over streamable HTTP on 127.0.0.1: hostile "
                    "payloads and fuzzing (bench hostile), concurrent clients, the busy limit, kill -9 "
                    "mid-write, LLM provider faults (local fake provider), cancellation, and a soak.")
    ap.add_argument("--out", default="bench-out/reliability", help="output directory (reliability.json, .md)")
    ap.add_argument("--only", default="", help=f"comma-separated sections (default all: {','.join(SECTIONS)})")
    ap.add_argument("--clients", type=int, default=20, help="concurrent MCP clients in the load test")
    ap.add_argument("--max-concurrency", type=int, default=8, help="TAPAS_MAX_CONCURRENCY for the load test")
    ap.add_argument("--crash-cycles", type=int, default=20, help="kill -9 / restart cycles")
    ap.add_argument("--soak-s", type=float, default=180.0, help="soak duration in seconds")
    ap.add_argument("--soak-clients", type=int, default=3)
    ap.add_argument("--fuzz", type=int, default=300, help="fuzz cases (bench hostile; 0: none)")
    ap.add_argument("--stdio", type=int, default=0, help="fuzz cases over real stdio (bench hostile)")
    ap.add_argument("--quick", action="store_true", help="CI smoke: 4 clients, 2 cycles, 10 s soak, 30 fuzz cases, "
                                                        "no payload corpus")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    sections = [s for s in a.only.split(",") if s] or list(SECTIONS)
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        ap.error(f"unknown sections {unknown}; known: {', '.join(SECTIONS)}")
    if a.quick:
        a.clients, a.crash_cycles, a.soak_s, a.fuzz = min(a.clients, 4), min(a.crash_cycles, 2), min(a.soak_s, 10), \
            min(a.fuzz, 30)
        if not a.only:
            sections = [s for s in sections if s != "hostile"]
    fig: dict[str, Any] = {"machine": machine_info(), "loadavg_start": os.getloadavg(),
                           "args": {k: v for k, v in vars(a).items()}, "seconds": {}}
    out = Path(a.out)
    with tempfile.TemporaryDirectory(prefix="tapas-reliability-") as tmp:
        work = Path(tmp)
        steps = {
            "hostile": lambda: _hostile(a.fuzz, a.stdio),
            "load": lambda: run_load(work / "load", clients=a.clients, max_concurrency=a.max_concurrency),
            "busy": lambda: run_busy(work / "busy"),
            "crash": lambda: {**run_crash(work / "crash", cycles=a.crash_cycles, seed=a.seed),
                              "world_exit": run_world_exit(work / "world")},
            "faults": lambda: _faults(work / "faults"),
            "cancel": lambda: {**run_cancel(work / "cancel"), "queued": run_cancel_queued(work / "queued")},
            "soak": lambda: run_soak(work / "soak", duration_s=a.soak_s, clients=a.soak_clients, seed=a.seed),
        }
        for name in sections:
            print(f"[reliability] {name} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            try:
                fig[name] = steps[name]()
            except Exception as exc:  # noqa: BLE001 - one broken section must not hide the others
                fig[name + "_error"] = repr(exc)[:500]
                print(f"[reliability] {name} failed: {exc!r}", file=sys.stderr)
            fig["seconds"][name] = round(time.perf_counter() - t0, 1)
    fig["loadavg_end"] = os.getloadavg()
    clean = _clean(fig) and not any(k.endswith("_error") for k in fig)
    lines = summary_lines(fig)
    lines += [f"{k}: FAILED: {v}" for k, v in fig.items() if k.endswith("_error")]
    lines.append("section seconds: " + ", ".join(f"{k} {v}" for k, v in fig["seconds"].items()))
    lines.append("result: " + ("all clean" if clean else "FINDINGS (see reliability.json)"))
    print("\n".join(lines))
    atomic_write_json(out / "reliability.json", fig)
    atomic_write_text(out / "reliability.md", "# tapas-mcp bench reliability\n\n```\n" + "\n".join(lines) + "\n```\n")
    return 0 if clean else 1


def _faults(work: Path) -> dict:
    f = run_faults(work / "fake")
    c = run_connect_faults(work / "connect")
    return {"cases": f["cases"] + c["cases"], "survived": f["survived"] + c["survived"], "rows": f["rows"] + c["rows"],
            "server_alive": f["server_alive"], "key_in_server_log": f["key_in_server_log"]}


def run_world_exit(workdir: Path) -> dict:
    """A world process (pybullet, started by reset_world) must end with the server: after SIGTERM and
    after kill -9 (it reads the server's pipe, so the kill leaves it at EOF)."""
    rows = []
    for how in ("sigterm", "kill9"):
        srv = ServerProc(Path(workdir) / how / "home").start()
        try:
            s = RawSession(srv.port)
            s.open()
            before = descendants(srv.pid)
            res = s.tool("reset_world", {"world": "tabletop"}, timeout=120)
            family = descendants(srv.pid)
            worlds = sorted(p for p in family - before if "world" in cmdline(p))
            if how == "sigterm":
                srv.stop()
            else:
                srv.kill9()
            t0 = time.monotonic()
            left = sorted(wait_gone(family, 20))
            rows.append({"how": how, "reset_ok": not res.get("isError"), "world_procs": len(worlds), "left": left,
                         "gone_s": round(time.monotonic() - t0, 2)})
        finally:
            srv.stop()
    return {"rows": rows, "ok": all(r["reset_ok"] and r["world_procs"] and not r["left"] for r in rows)}
