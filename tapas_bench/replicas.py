"""``tapas-mcp bench replicas``: the team deployment's figures (``deploy/local.sh``: PostgreSQL, a
Chroma server, stateless replicas behind HAProxy), and the driver the replica tests share.

Figures, each for the same load (``--clients`` concurrent MCP clients, asyncio tasks in this process):

* ``cheap``  — ``get_workspace`` on an existing workspace (one store read): calls/s, p50/p95;
* ``solve``  — ``solve`` of LLM+P blocksworld problems given as PDDL (a new workspace, a planner job in
  the replica's sandbox, the plan stored): solves/s, p50/p95;

each with 1 replica (replica 1's own URL) and with 2 (through the balancer, round-robin): the ratio
is the scaling; and with 1 replica of twice the sandbox workers (``--workers``; one more replica on
the same store), to tell more processes from more planner slots. Then the same single-replica load
on PostgreSQL (replica 1) and on SQLite (one more replica with its own ``TAPAS_HOME`` and no
``TAPAS_DB_URL``). The machine's cores
bound the ratio: replicas, PostgreSQL, HAProxy, the planners and this client share them, so on 2
cores 2 replicas cannot reach 2x; the output says how many cores there were.

``--quick`` is a smoke run (few calls); ``--out DIR`` writes ``replicas.json`` and ``replicas.md``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_bench import REPO
from tapas_bench.reliability.server import free_port
from tapas_bench.reliability.server import structured as data
from tapas_bench.system import hardware, llmp_dir, load_average, pct, versions

__all__ = ["Deployment", "LOCAL_SH", "client", "data", "main", "render_markdown", "run_load", "start_replica"]

LOCAL_SH = REPO / "deploy" / "local.sh"


def client(url: str, token: str, *, transport: Any = None, read_s: float = 300, **kw: Any):
    """An MCP client (streamable HTTP) for ``url`` sending the bearer ``token``; ``transport`` (an
    ``httpx2`` transport) to route requests yourself; ``kw`` goes to ``mcp.Client`` (``mode``, callbacks)."""
    import httpx2
    from mcp import Client
    from mcp.client.streamable_http import streamable_http_client

    http = httpx2.AsyncClient(headers={"Authorization": f"Bearer {token}"}, transport=transport,
                              timeout=httpx2.Timeout(30, read=read_s))
    return Client(streamable_http_client(url, http_client=http), **kw)


@dataclass
class Deployment:
    """What ``deploy/local.sh up`` printed; :meth:`down` stops it (idempotent)."""

    balancer: str
    replicas: list[str]
    token: str
    db_url: str
    chroma_url: str
    status: str
    run_dir: Path
    up_s: float = 0.0
    lines: list[str] = field(default_factory=list)

    @classmethod
    def up(cls, env: dict[str, str] | None = None, *, replicas: int = 2, timeout_s: float = 300) -> "Deployment":
        """Start the set (raises :class:`RuntimeError` with the script's stderr when it fails); in
        ``$TAPAS_DEPLOY_DIR`` when that is set (``.ci/run`` sets it, to ``down`` it whatever happens)."""
        run_env = {**os.environ, **(env or {}), "TAPAS_DEPLOY_REPLICAS": str(replicas),
                   "TAPAS_PYTHON": sys.executable}
        t0 = time.monotonic()
        out = subprocess.run(["bash", str(LOCAL_SH), "up"], env=run_env, capture_output=True, text=True,
                             timeout=timeout_s, stdin=subprocess.DEVNULL)
        if out.returncode != 0:
            raise RuntimeError(f"deploy/local.sh up failed (exit {out.returncode}):\n{out.stderr[-4000:]}")
        lines = out.stdout.splitlines()
        one = {k: v for k, _, v in (line.partition(" ") for line in lines) if k != "replica"}
        return cls(balancer=one["balancer"], replicas=[line.split(" ", 1)[1] for line in lines if line.startswith("replica ")],
                   token=one["token"], db_url=one["db-url"], chroma_url=one["chroma-url"], status=one["status"],
                   run_dir=Path(one["run-dir"]), up_s=round(time.monotonic() - t0, 1), lines=lines)

    def _script(self, *args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(LOCAL_SH), *args, str(self.run_dir)], capture_output=True, text=True,
                              timeout=120, stdin=subprocess.DEVNULL)

    def kill_replica(self, n: int) -> None:
        out = self._script("kill-replica", str(n))
        if out.returncode != 0:
            raise RuntimeError(f"deploy/local.sh kill-replica {n} failed: {out.stderr}")

    def down(self) -> subprocess.CompletedProcess:
        return self._script("down")

    def pid(self, part: str) -> int:
        """The pid of ``part`` (``replica-1``, ``haproxy``, ``chroma``; a killed replica's is in ``.killed``)."""
        path = self.run_dir / f"{part}.pid"
        return int((path if path.exists() else path.with_suffix(".killed")).read_text())

    def backend_status(self) -> dict[str, str]:
        """HAProxy's view of each replica (``host:port`` -> ``UP``/``DOWN``/...), from its status page."""
        import httpx2

        rows = httpx2.get(self.status + ";csv", timeout=10).text.splitlines()
        return {r.split(",")[1]: r.split(",")[17] for r in rows
                if r.startswith("tapas,") and r.split(",")[1] not in ("FRONTEND", "BACKEND")}


def start_replica(env: dict[str, str], token: str, home: Path, *, wait_s: float = 120) -> tuple[subprocess.Popen, str]:
    """One more stateless replica (its own process, not behind the balancer): ``env`` over a clean
    environment (no TAPAS_* of ours), its URL once it listens."""
    port = free_port()
    full = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    full.update({"TAPAS_HOME": str(home), "TAPAS_HTTP_TOKEN": token, "TAPAS_HTTP_STATE_KEY": secrets.token_hex(32),
                 **env})
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp", "serve", "--http", "--stateless", "--port", str(port)],
                            env=full, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return proc, f"http://127.0.0.1:{port}/mcp"
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError(f"the extra replica did not start on port {port}") from None
            time.sleep(0.2)


def stop_replica(proc: subprocess.Popen) -> None:
    """SIGTERM to its session (server and workers), then SIGKILL."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=15)
            return
        except subprocess.TimeoutExpired:
            continue


# ------------------------------------------------------------------------------------ load


async def run_load(url: str, token: str, clients: int, calls: int,
                   call: Callable[[Any, int, int], Awaitable[None]],
                   warm: Callable[[Any, int, int], Awaitable[None]] | None = None) -> dict[str, Any]:
    """``clients`` concurrent clients on ``url``, each making ``calls`` calls ``call(client, i, j)``;
    the per-call latencies and the throughput over the whole run (connect and one untimed ``warm``
    call per client excluded)."""
    lat: list[float] = []
    errors: list[str] = []
    ready = asyncio.Event()
    opened = 0

    async def one(i: int) -> None:
        nonlocal opened
        async with client(url, token) as c:
            if warm is not None:
                try:
                    await warm(c, i, -1)
                except Exception as exc:  # noqa: BLE001 - counted; the barrier must not wait for it
                    errors.append(f"warm-up: {type(exc).__name__}: {exc}"[:200])
            opened += 1
            if opened == clients:
                ready.set()
            await ready.wait()
            for j in range(calls):
                t = time.perf_counter()
                try:
                    await call(c, i, j)
                except Exception as exc:  # noqa: BLE001 - counted, the figure says how many failed
                    errors.append(f"{type(exc).__name__}: {exc}"[:200])
                    continue
                lat.append(time.perf_counter() - t)

    tasks = [asyncio.create_task(one(i)) for i in range(clients)]
    await ready.wait()
    t0 = time.perf_counter()
    await asyncio.gather(*tasks)
    wall = time.perf_counter() - t0
    return {"clients": clients, "calls": clients * calls, "ok": len(lat), "errors": len(errors),
            "first_errors": errors[:3], "wall_s": round(wall, 2), "per_s": round(len(lat) / wall, 2) if wall else 0.0,
            "p50_ms": round(pct(lat, .5) * 1e3, 1), "p95_ms": round(pct(lat, .95) * 1e3, 1)}


def _problems(n: int) -> tuple[str, list[str]]:
    bw = llmp_dir() / "blocksworld"
    if not bw.is_dir():
        raise SystemExit(f"bench replicas: no LLM+P blocksworld under {llmp_dir()} (set TAPAS_LLMP_DATA)")
    probs = sorted((bw / "problems").glob("p*.pddl"))
    return (bw / "domain.pddl").read_text(), [probs[k % len(probs)].read_text() for k in range(n)]


async def _ok(res: Any) -> dict:
    if res.is_error:
        raise RuntimeError(json.dumps(data(res))[:200])
    return data(res)


async def _figures(url: str, token: str, args: argparse.Namespace, domain: str, problems: list[str]) -> dict:
    async with client(url, token) as c:
        ws = (await _ok(await c.call_tool("load_pddl", {"domain_pddl": domain, "problem_pddl": problems[0]})))["workspace"]

    async def cheap(c: Any, i: int, j: int) -> None:
        await _ok(await c.call_tool("get_workspace", {"workspace": ws}))

    async def solve(c: Any, i: int, j: int) -> None:
        out = await _ok(await c.call_tool("solve", {"domain_pddl": domain,
                                                    "problem_pddl": problems[(i * args.solves + j) % len(problems)]}))
        if out["result"]["status"] != "solved":
            raise RuntimeError(out["result"]["status"])

    return {"cheap": await run_load(url, token, args.clients, args.calls, cheap, warm=cheap),
            "solve": await run_load(url, token, args.clients, args.solves, solve, warm=cheap)}


def _ratio(a: float, b: float) -> float | None:
    return round(a / b, 2) if b else None


async def _run(args: argparse.Namespace) -> dict[str, Any]:
    domain, problems = _problems(20)
    report: dict[str, Any] = {"hardware": hardware(), "versions": versions(),
                              "load": {"clients": args.clients, "cheap_calls_per_client": args.calls,
                                       "solves_per_client": args.solves, "sandbox_workers": args.workers,
                                       "quick": args.quick}}
    # every client's call runs at once on 1 replica (no `busy` refusal): the queue is the sandbox pool's
    limits = {"TAPAS_SANDBOX_WORKERS": str(args.workers), "TAPAS_MAX_CONCURRENCY": str(max(4, args.clients))}
    dep = Deployment.up(limits)
    report["deploy_up_s"], report["run_dir"] = dep.up_s, str(dep.run_dir)
    extras: list[subprocess.Popen] = []
    try:
        with tempfile.TemporaryDirectory(prefix="tapas-bench-extra.") as home:
            one = await _figures(dep.replicas[0], dep.token, args, domain, problems)
            two = await _figures(dep.balancer, dep.token, args, domain, problems)
            # the same PostgreSQL store, 1 replica with both replicas' sandbox workers: is the gain
            # of 2 replicas more processes, or only more sandbox workers?
            doubled = {**limits, "TAPAS_SANDBOX_WORKERS": str(2 * args.workers), "TAPAS_DB_URL": dep.db_url}
            proc, wide_url = start_replica(doubled, dep.token, Path(home) / "wide")
            extras.append(proc)
            wide = await _figures(wide_url, dep.token, args, domain, problems)
            proc, sqlite_url = start_replica(limits, dep.token, Path(home) / "sqlite")
            extras.append(proc)
            sqlite = await _figures(sqlite_url, dep.token, args, domain, problems)
    finally:
        for proc in extras:
            stop_replica(proc)
        dep.down()
    report["replicas"] = {"1": one, "2": two, "1_double_workers": wide}
    report["scaling"] = {k: _ratio(two[k]["per_s"], one[k]["per_s"]) for k in ("cheap", "solve")}
    report["scaling_vs_double_workers"] = {k: _ratio(two[k]["per_s"], wide[k]["per_s"]) for k in ("cheap", "solve")}
    report["store"] = {"postgresql": one, "sqlite": sqlite,
                       "pg_over_sqlite_throughput": {k: _ratio(one[k]["per_s"], sqlite[k]["per_s"]) for k in ("cheap", "solve")}}
    report["load_avg_end"] = load_average()
    cores = report["hardware"]["usable_cores"]
    report["note"] = (f"{cores} usable cores shared by the replicas, PostgreSQL, HAProxy, the planner jobs and this "
                      "client process: a ratio near 1 for 2 replicas is the machine's limit, not the design's")
    return report


def render_markdown(r: dict[str, Any]) -> str:
    hw = r["hardware"]
    rows = ["| load | store | replicas | per s | p50 ms | p95 ms | ok / calls |", "|---|---|---|---|---|---|---|"]
    for kind in ("cheap", "solve"):
        w = r["load"]["sandbox_workers"]
        for label, store, fig in (
                (f"1 ({w} workers)", "PostgreSQL", r["replicas"]["1"][kind]),
                (f"2 ({w} workers each, balancer)", "PostgreSQL", r["replicas"]["2"][kind]),
                (f"1 ({2 * w} workers)", "PostgreSQL", r["replicas"]["1_double_workers"][kind]),
                (f"1 ({w} workers)", "SQLite", r["store"]["sqlite"][kind])):
            rows.append(f"| {kind} | {store} | {label} | {fig['per_s']} | {fig['p50_ms']} | {fig['p95_ms']} | "
                        f"{fig['ok']} / {fig['calls']} |")
    return "\n".join([
        f"Machine: {hw['cpu']}, {hw['usable_cores']} usable cores, {hw['ram_gb']} GB; load average at start "
        f"{hw['load_avg_start']}, at end {r['load_avg_end']}. {r['load']['clients']} concurrent clients; cheap = "
        f"`get_workspace` ({r['load']['cheap_calls_per_client']} per client), solve = `solve` of LLM+P blocksworld "
        f"PDDL ({r['load']['solves_per_client']} per client). `deploy/local.sh up` took {r['deploy_up_s']} s.",
        "", *rows, "",
        f"Scaling 2 replicas / 1: cheap {r['scaling']['cheap']}x, solve {r['scaling']['solve']}x "
        f"(2 replicas / 1 replica with as many sandbox workers: cheap {r['scaling_vs_double_workers']['cheap']}x, "
        f"solve {r['scaling_vs_double_workers']['solve']}x). "
        f"PostgreSQL / SQLite throughput (1 replica): cheap {r['store']['pg_over_sqlite_throughput']['cheap']}x, "
        f"solve {r['store']['pg_over_sqlite_throughput']['solve']}x.", "", f"Note: {r['note']}.", ""])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tapas-mcp bench replicas", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--clients", type=int, default=None, help="concurrent clients (default 8; --quick 2)")
    p.add_argument("--calls", type=int, default=None, help="cheap calls per client (default 25; --quick 3)")
    p.add_argument("--solves", type=int, default=None, help="solves per client (default 4; --quick 1)")
    p.add_argument("--workers", type=int, default=2, help="sandbox workers per replica (TAPAS_SANDBOX_WORKERS)")
    p.add_argument("--quick", action="store_true", help="a smoke run: few calls")
    p.add_argument("--out", type=Path, default=None, help="write replicas.json and replicas.md here")
    args = p.parse_args(argv)
    args.clients = args.clients or (2 if args.quick else 8)
    args.calls = args.calls or (3 if args.quick else 25)
    args.solves = args.solves or (1 if args.quick else 4)
    report = asyncio.run(_run(args))
    md = render_markdown(report)
    print(md)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "replicas.json").write_text(json.dumps(report, indent=1))
        (args.out / "replicas.md").write_text(md)
    failed = sum(f[k]["errors"] for f in (*report["replicas"].values(), report["store"]["sqlite"])
                 for k in ("cheap", "solve"))
    if failed:
        print(f"bench replicas: {failed} calls failed (first errors in the JSON)", file=sys.stderr)
    return 1 if failed else 0
