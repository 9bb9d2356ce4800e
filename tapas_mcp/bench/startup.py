"""``tapas-mcp bench startup``: how soon the server answers ``initialize``, side by side with a bare
``MCPServer`` that has one tool (same interpreter, same machine, runs interleaved so load drift
hits both alike).

Per run and server: spawn -> ``initialize`` answered (the figure clients wait for at every launch),
-> ``tools/list`` answered; for TAPAS-MCP also the first heavy tool call after the handshake
(``solve`` of a two-block PDDL problem: it waits for the sandbox that warms up in the background)
and a second one. Reports medians, the ratio of the ``initialize`` medians (target <= 1.3) and the
load average; ``--check`` exits 1 when the ratio is above ``--max-ratio``; ``--out DIR`` writes
``startup.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["main", "measure"]

BARE_SERVER = '''\
from mcp.server import MCPServer

server = MCPServer(name="bare")


@server.tool()
def ping() -> str:
    """Answer pong."""
    return "pong"


server.run("stdio")
'''

DOMAIN = """(define (domain bw) (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x) :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action stack :parameters (?x ?y) :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y))))"""
PROBLEM = """(define (problem p) (:domain bw) (:objects a b)
  (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (on a b)))"""

INIT = {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
    "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "bench-startup", "version": "1"}}}


class _Proc:
    """A stdio MCP server process with line-oriented JSON-RPC and deadlines."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     env=env)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.proc.stdout, selectors.EVENT_READ)
        self.buf = b""
        self.next_id = 1

    def send(self, msg: dict[str, Any]) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((json.dumps(msg) + "\n").encode())
        self.proc.stdin.flush()

    def reply(self, msg_id: int, timeout: float) -> tuple[float, dict[str, Any]]:
        """Seconds since spawn when the answer to ``msg_id`` arrived, and the answer."""
        deadline = time.perf_counter() + timeout
        while True:
            while b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if msg.get("id") == msg_id:
                    return time.perf_counter() - self.t0, msg
            left = deadline - time.perf_counter()
            if left <= 0 or not self.sel.select(left):
                raise TimeoutError(f"no answer to request {msg_id} within {timeout:g} s")
            chunk = os.read(self.proc.stdout.fileno(), 1 << 20)  # type: ignore[union-attr]
            if not chunk:
                raise RuntimeError(f"the server exited (code {self.proc.poll()})")
            self.buf += chunk

    def request(self, method: str, params: dict[str, Any] | None, timeout: float) -> tuple[float, dict[str, Any]]:
        self.next_id += 1
        self.send({"jsonrpc": "2.0", "id": self.next_id, "method": method, **({"params": params} if params else {})})
        return self.reply(self.next_id, timeout)

    def close(self) -> None:
        try:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        finally:
            self.sel.close()


def _one(argv: list[str], env: dict[str, str], *, heavy: bool, timeout: float) -> dict[str, float]:
    p = _Proc(argv, env)
    try:
        p.send(INIT)
        t_init, _ = p.reply(1, timeout)
        p.send({"jsonrpc": "2.0", "method": "notifications/initialized"})
        t_list, listed = p.request("tools/list", None, timeout)
        out = {"initialize_s": t_init, "tools_list_s": t_list,
               "tools_list_bytes": float(len(json.dumps(listed["result"], separators=(",", ":"))))}
        if heavy:
            args = {"name": "solve", "arguments": {"domain_pddl": DOMAIN, "problem_pddl": PROBLEM}}
            t0 = time.perf_counter()
            _, first = p.request("tools/call", args, timeout)
            out["first_solve_s"] = time.perf_counter() - t0
            if first.get("result", {}).get("isError"):
                raise RuntimeError(f"first solve failed: {json.dumps(first)[:300]}")
            t0 = time.perf_counter()
            p.request("tools/call", args, timeout)
            out["second_solve_s"] = time.perf_counter() - t0
        return out
    finally:
        p.close()


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return None


def measure(runs: int = 5, *, timeout: float = 120.0) -> dict[str, Any]:
    """Interleaved runs of the bare server and TAPAS-MCP; medians and the ``initialize`` ratio."""
    work = Path(tempfile.mkdtemp(prefix="tapas-bench-startup-"))
    bare = work / "bare_server.py"
    bare.write_text(BARE_SERVER, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    rows: dict[str, list[dict[str, float]]] = {"bare": [], "tapas": []}
    load_before = _load()
    for i in range(runs):
        order = ("bare", "tapas") if i % 2 == 0 else ("tapas", "bare")
        for name in order:
            if name == "bare":
                rows["bare"].append(_one([sys.executable, str(bare)], env, heavy=False, timeout=timeout))
            else:
                home = {**env, "TAPAS_HOME": str(work / f"home{i}")}
                rows["tapas"].append(_one([sys.executable, "-m", "tapas_mcp"], home, heavy=True, timeout=timeout))

    def med(name: str, key: str) -> float | None:
        vals = [r[key] for r in rows[name] if key in r]
        return round(statistics.median(vals), 3) if vals else None

    summary = {name: {key: med(name, key) for key in rows[name][0]} for name in rows}
    ratio = summary["tapas"]["initialize_s"] / summary["bare"]["initialize_s"]
    return {"runs": runs, "python": sys.version.split()[0], "cpus": os.cpu_count(), "load_before": load_before,
            "load_after": _load(), "median": summary, "initialize_ratio": round(ratio, 3),
            "raw": {k: [{m: round(x, 4) for m, x in r.items()} for r in v] for k, v in rows.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tapas-mcp bench startup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per server (interleaved; default 5)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for each answer")
    ap.add_argument("--max-ratio", type=float, default=1.3, help="target for initialize(tapas) / initialize(bare)")
    ap.add_argument("--check", action="store_true", help="exit 1 when the ratio is above --max-ratio")
    ap.add_argument("--out", default=None, help="directory for startup.json")
    args = ap.parse_args(argv)
    res = measure(args.runs, timeout=args.timeout)
    b, t = res["median"]["bare"], res["median"]["tapas"]
    lines = [
        f"startup, median of {res['runs']} interleaved runs (python {res['python']}, {res['cpus']} CPUs, "
        f"load {res['load_before']} -> {res['load_after']}):",
        f"  initialize answered   bare MCPServer {b['initialize_s']:.3f} s   tapas-mcp {t['initialize_s']:.3f} s   "
        f"ratio {res['initialize_ratio']:.2f} (target <= {args.max_ratio:g})",
        f"  tools/list answered   bare {b['tools_list_s']:.3f} s   tapas-mcp {t['tools_list_s']:.3f} s "
        f"({int(t['tools_list_bytes'])} bytes)",
        f"  first solve after the handshake {t['first_solve_s']:.3f} s (waits for the sandbox warm-up), "
        f"second {t['second_solve_s']:.3f} s",
    ]
    print("\n".join(lines))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "startup.json").write_text(json.dumps(res, indent=1), encoding="utf-8")
    return 1 if args.check and res["initialize_ratio"] > args.max_ratio else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
