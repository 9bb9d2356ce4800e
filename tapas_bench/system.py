"""``tapas-mcp bench system``: our own costs, side by side in one run, printed as ratios.

Sections (``--only`` picks some; ``--quick`` shrinks all of them to a CI-sized run):

* ``solve``   — the ``solve`` tool through the MCP server (a real stdio client talking to
  ``python -m tapas_mcp``, or ``--transport inprocess``) vs the planner called directly in this
  process (our PDDL reader + the same planner configuration that won inside the server, no server,
  no sandbox: ``solver.job_solve``, the job's own work, in this process; when the portfolio's second
  configuration won, the same schedule: the first choice for the stagger, then the second) on the
  LLM+P ground-truth problems (default all 140; ``--domains``, ``--limit``).
  Interleaved per problem, so machine load drifts hit both paths alike, with a pause of ``SETTLE_S``
  before each timed call (the sandbox reaps a job after answering it). p50/p95 of both, the
  per-problem overhead (mcp - direct), the ratio of the medians, of the totals and the median of the
  per-problem ratios.
* ``sandbox`` — latency of a sandboxed job: fork of a warm zygote vs a fresh interpreter per job.
* ``stdio``   — round trip of cheap tools over real stdio: ``get_workspace`` on an unknown id (the
  error path: server only) and ``list_skills`` (the warm world process answers); the same calls
  through the in-process transport for the ratio.
* ``memory``  — ``MemoryStore.recall`` latency at 1k and 10k entries (fresh temporary home;
  embedding of the query included).
* ``skills``  — the tabletop world in this process: idle sim steps/s, steps/s during skills,
  seconds per pick and per place (colour tower of 4 blocks over seeds).
* ``execution`` — ``execute_plan`` LLM calls and seconds per step on the demo tower, the knocked
  tower (re-plan) and the kitchen task, with an LLM and deterministic-only (``bench/execution.py``).

Hardware (CPU model, cores, RAM), the load average before/after each section (the machine may be
shared) and versions (Python, UP, planners, Java, pybullet, mcp) are printed with the figures;
``--out`` gets ``system.json`` and ``system.md``. The old ``bench/*.py`` scripts are thin wrappers
of these sections.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from tapas_bench import REPO
from tapas_mcp.bench import execution
from tapas_mcp.bench.common import BenchError, atomic_write_json, atomic_write_text
from tapas_mcp.config import Settings, load_settings
from tapas_mcp.errors import InvalidInput
from tapas_mcp.planning import solver
from tapas_mcp.planning.api import PORTFOLIO_SECOND, PORTFOLIO_STAGGER_S
from tapas_mcp.planning.sandbox import SandboxPool
from tapas_mcp.planning.sandbox.pool import zygote_env

__all__ = [
    "LLMP_DOMAINS", "SECTIONS", "bench_memory", "bench_sandbox", "bench_skills", "bench_solve", "bench_stdio",
    "hardware", "llmp_dir", "load_average", "main", "pct", "render_markdown", "versions",
]

LLMP_DOMAINS = ("barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld")
SECTIONS = ("solve", "sandbox", "stdio", "memory", "skills", "execution")


def llmp_dir() -> Path:
    """The LLM+P ground truth: the setting ``llmp_data`` (``TAPAS_LLMP_DATA``, as ``bench llmp``) or
    ``../shared/benchmarks/llmp``."""
    return load_settings().llmp_data or REPO.parent / "shared" / "benchmarks" / "llmp"


def pct(xs: list[float], q: float) -> float:
    """Nearest-rank percentile on (n - 1) (0 for an empty list)."""
    if not xs:
        return 0.0
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def _stats_ms(xs: list[float]) -> dict[str, float]:
    return {"n": len(xs), "p50_ms": round(pct(xs, .5) * 1e3, 2), "p95_ms": round(pct(xs, .95) * 1e3, 2),
            "max_ms": round(max(xs) * 1e3, 2) if xs else 0.0,
            "mean_ms": round(statistics.mean(xs) * 1e3, 2) if xs else 0.0}


def _ratio(a: float, b: float) -> float | None:
    return round(a / b, 2) if b else None


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        return []


# ------------------------------------------------------------------------------------ machine


def hardware() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    ram_gb = None
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram_gb = round(int(line.split()[1]) / 1024 / 1024, 1)
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover
        usable = os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": usable, "ram_gb": ram_gb,
            "machine": platform.machine(), "kernel": platform.release(), "load_avg_start": load_average()}


def versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in ("tapas-mcp", "unified-planning", "up-fast-downward", "up-enhsp", "up-tamer", "pybullet", "mcp",
                 "chromadb", "onnxruntime"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    try:
        p = subprocess.run(["java", "-version"], check=False, capture_output=True, text=True, timeout=20)
        out["java"] = (p.stderr or p.stdout).splitlines()[0].strip() if (p.stderr or p.stdout) else None
    except (OSError, subprocess.SubprocessError):
        out["java"] = None
    return out


# ------------------------------------------------------------------------------------ solve


def _problems(domains: list[str], limit: int | None) -> list[tuple[str, str, str, str]]:
    root = llmp_dir()
    if not root.is_dir():
        raise InvalidInput(f"LLM+P ground truth not found at {root}", hint="set TAPAS_LLMP_DATA")
    out = []
    for d in domains:
        dom = (root / d / "domain.pddl").read_text(encoding="utf-8")
        files = sorted((root / d / "problems").glob("p*.pddl"))
        for p in files[:limit] if limit else files:
            out.append((d, p.stem, dom, p.read_text(encoding="utf-8")))
    return out


def _direct(dom: str, prob: str, planner: str, timeout_s: float) -> tuple[float, str]:
    """The sandbox job's own work (``solver.job_solve``: our reader, the planner, the validation of its
    plan, the result as JSON) in this process, with ``planner`` named: the server's solve minus the
    server, the sandbox and the portfolio race."""
    t = time.perf_counter()
    res = solver.job_solve({"domain": dom, "problem": prob, "planner": planner, "timeout_s": timeout_s})
    return time.perf_counter() - t, res.get("status") or "error"


def _direct_schedule(dom: str, prob: str, planner: str, timeout_s: float) -> tuple[float, str, float | None]:
    """The direct baseline of the configuration that won inside the server: the planner itself, or, when
    the portfolio's second slot won, the same schedule without the server: the first choice alone for
    the stagger, then the second configuration (time = stagger + its own time). Returns (seconds, status,
    the second configuration's own seconds or None)."""
    if planner != PORTFOLIO_SECOND:
        return (*_direct(dom, prob, planner, timeout_s), None)
    first_s, first_status = _direct(dom, prob, "auto", PORTFOLIO_STAGGER_S)
    if first_status == "solved":
        return first_s, first_status, None
    own_s, status = _direct(dom, prob, planner, max(1.0, timeout_s - PORTFOLIO_STAGGER_S))
    return PORTFOLIO_STAGGER_S + own_s, status, own_s


#: pause before each timed call of the solve section: the sandbox reaps a job (and the kernel tears its
#: namespaces down) after the answer, work that must not land on the next measurement's clock
SETTLE_S = 0.3


@contextlib.asynccontextmanager
async def _client(transport: str, home: str, **kw):
    # the MCP SDK and the server (heavy): only the sections that talk to the server import them
    from mcp import Client

    if transport == "stdio":
        from mcp import StdioServerParameters
        from mcp.client.stdio import stdio_client

        env = {"TAPAS_HOME": home}
        params = StdioServerParameters(command=sys.executable, args=["-m", "tapas_mcp", "serve"], env=env)
        # the server's stderr goes to a file in its home (a real fd: also works under captured stderr)
        with open(Path(home) / "server-stderr.log", "w", encoding="utf-8") as errlog:  # noqa: ASYNC230 - once
            async with Client(stdio_client(params, errlog=errlog), read_timeout_seconds=900, **kw) as c:
                yield c
    else:
        from tapas_mcp.server import build_server

        async with Client(build_server(load_settings(env={}, home=home)), **kw) as c:
            yield c


async def bench_solve(domains: list[str], limit: int | None, *, transport: str = "stdio", timeout_s: float = 120.0,
                      log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """MCP solve vs direct planner, interleaved per problem (see the module docstring)."""
    # the planners the direct path starts get the environment the sandboxed ones get (a fixed hash seed
    # for Fast Downward's Python translator, one thread for numeric libraries, two malloc arenas)
    os.environ.update({k: v for k, v in zygote_env().items() if k.startswith(("PYTHONHASHSEED", "MALLOC_"))
                       or k.endswith("_NUM_THREADS")})
    cases = _problems(domains, limit)
    rows = []
    with tempfile.TemporaryDirectory(prefix="tapas-bench-solve-") as home:
        async with _client(transport, home) as client:
            d0, p0 = cases[0][2], cases[0][3]
            await client.call_tool("solve", {"domain_pddl": d0, "problem_pddl": p0})  # warm-up: zygotes, imports
            await asyncio.to_thread(_direct, d0, p0, "auto", timeout_s)
            for i, (dname, pname, dom, prob) in enumerate(cases, 1):
                await asyncio.sleep(SETTLE_S)
                t = time.perf_counter()
                res = await client.call_tool("solve", {"domain_pddl": dom, "problem_pddl": prob, "timeout_s": timeout_s})
                mt = time.perf_counter() - t
                r = (res.structured_content or {}).get("result") or {}
                planner = r.get("planner") or "auto"
                await asyncio.sleep(SETTLE_S)  # the sandbox reaps its job after answering: not on direct's clock
                dt, dstatus, own = await asyncio.to_thread(_direct_schedule, dom, prob, planner, timeout_s)
                rows.append({"domain": dname, "problem": pname, "planner": planner, "mcp_s": round(mt, 4),
                             "mcp_status": r.get("status", "error"), "valid": (r.get("validation") or {}).get("valid"),
                             "direct_s": round(dt, 4), "direct_status": dstatus,
                             **({"direct_second_own_s": round(own, 4)} if own is not None else {})})
                log(f"  solve [{i}/{len(cases)}] {dname} {pname}: mcp {mt:.3f} s ({r.get('status')}, {planner}) "
                    f"direct {dt:.3f} s ({dstatus})")
    return summarise_solve(rows, transport)


def summarise_solve(rows: list[dict[str, Any]], transport: str) -> dict[str, Any]:
    """Figures of the solve section from its per-problem rows (problems solved by both paths).

    The overhead is also split by which planner won inside the server. When the portfolio's second
    configuration won, both times include the stagger: the first choice ran alone for
    ``PORTFOLIO_STAGGER_S`` before the second started, and the direct baseline runs the same schedule
    (``_direct_schedule``; the second configuration's own time is ``direct_second_own_s``).
    """
    both = [r for r in rows if r["mcp_status"] == "solved" and r["direct_status"] == "solved"]
    m = [r["mcp_s"] for r in both]
    d = [r["direct_s"] for r in both]
    over = [a - b for a, b in zip(m, d)]
    per_domain = {}
    for dn in dict.fromkeys(r["domain"] for r in rows):
        mine = [r for r in both if r["domain"] == dn]
        per_domain[dn] = {"problems": sum(r["domain"] == dn for r in rows), "solved_both": len(mine),
                          "mcp_total_s": round(sum(r["mcp_s"] for r in mine), 2),
                          "direct_total_s": round(sum(r["direct_s"] for r in mine), 2)}

    def split(pred) -> dict[str, Any]:
        o = [r["mcp_s"] - r["direct_s"] for r in both if pred(r)]
        return {"n": len(o), "p50_ms": round(pct(o, .5) * 1e3, 1), "p95_ms": round(pct(o, .95) * 1e3, 1)}

    return {
        "transport": transport, "problems": len(rows), "solved_both": len(both),
        "mcp_solved": sum(r["mcp_status"] == "solved" for r in rows),
        "direct_solved": sum(r["direct_status"] == "solved" for r in rows),
        "mcp_valid": sum(r["valid"] is True for r in rows),
        "mcp": {"p50_s": round(pct(m, .5), 4), "p95_s": round(pct(m, .95), 4), "total_s": round(sum(m), 2)},
        "direct": {"p50_s": round(pct(d, .5), 4), "p95_s": round(pct(d, .95), 4), "total_s": round(sum(d), 2)},
        "overhead": {"p50_ms": round(pct(over, .5) * 1e3, 1), "p95_ms": round(pct(over, .95) * 1e3, 1),
                     "mean_ms": round(statistics.mean(over) * 1e3, 1) if over else 0.0},
        "overhead_first_choice": split(lambda r: r["planner"] != PORTFOLIO_SECOND),
        "overhead_portfolio_second": {**split(lambda r: r["planner"] == PORTFOLIO_SECOND),
                                      "planner": PORTFOLIO_SECOND, "stagger_s": PORTFOLIO_STAGGER_S},
        "ratio_of_medians": _ratio(pct(m, .5), pct(d, .5)), "ratio_of_totals": _ratio(sum(m), sum(d)),
        "median_ratio": round(statistics.median(a / b for a, b in zip(m, d) if b), 3) if both else None,
        "per_domain": per_domain, "rows": rows,
    }


# ------------------------------------------------------------------------------------ sandbox

_SANDBOX_DOMAIN = """from unified_planning.shortcuts import *
Block = UserType("Block")
clear = Fluent("clear", BoolType(), b=Block)
pick = InstantaneousAction("pick", b=Block)
pick.add_precondition(clear(pick.parameter("b")))
pick.add_effect(clear(pick.parameter("b")), False)
problem = Problem("bench")
problem.add_fluent(clear, default_initial_value=False)
problem.add_action(pick)
"""


def _sandbox_payload(kind: str) -> dict:
    if kind == "build_model":
        return {"parts": [{"stage": "domain", "code": _SANDBOX_DOMAIN}], "stage": "domain"}
    return {}


def bench_sandbox(jobs: int, kind: str = "up_selftest", *, fresh_jobs: int | None = None) -> dict[str, Any]:
    """Wall time per job as the caller sees it (``SandboxPool.run``): warm zygote vs fresh process."""
    settings = Settings(sandbox_workers=1)

    def run(pool, n: int, warm: int) -> list[float]:
        for _ in range(warm):
            pool.run(kind, _sandbox_payload(kind), profile="code", timeout_s=60)
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            pool.run(kind, _sandbox_payload(kind), profile="code", timeout_s=60)
            ts.append(time.perf_counter() - t)
        return ts

    with SandboxPool(settings) as pool:
        z = run(pool, jobs, 2)
        layers = pool.report()
    with SandboxPool(settings, zygote=False) as pool:
        f = run(pool, fresh_jobs or jobs, 0)
    zs, fs = _stats_ms(z), _stats_ms(f)
    return {"kind": kind, "mode": layers.mode, "layers": list(layers.layers), "zygote": zs, "fresh": fs,
            "fresh_over_zygote_p50": _ratio(fs["p50_ms"], zs["p50_ms"])}


# ------------------------------------------------------------------------------------ stdio


async def _rtt(client, calls: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    t = time.perf_counter()
    await client.call_tool("list_skills", {"world": "tabletop"})  # starts the world process
    out["list_skills_first_s"] = round(time.perf_counter() - t, 3)
    for name, args in (("get_workspace", {"workspace": "ws-doesnotexist0000"}), ("list_skills", {"world": "tabletop"})):
        await client.call_tool(name, args)
        ts = []
        for _ in range(calls):
            t = time.perf_counter()
            await client.call_tool(name, args)
            ts.append(time.perf_counter() - t)
        out[name] = _stats_ms(ts)
    return out


async def bench_stdio(calls: int) -> dict[str, Any]:
    """Round trip of cheap tools over a real stdio connection, and in process for the ratio."""
    res: dict[str, Any] = {}
    for transport in ("stdio", "inprocess"):
        with tempfile.TemporaryDirectory(prefix="tapas-bench-rtt-") as home:
            t = time.perf_counter()
            async with _client(transport, home) as client:
                connect = time.perf_counter() - t
                res[transport] = {"connect_s": round(connect, 3), **await _rtt(client, calls)}
    for tool in ("get_workspace", "list_skills"):
        res[f"{tool}_stdio_over_inprocess_p50"] = _ratio(res["stdio"][tool]["p50_ms"], res["inprocess"][tool]["p50_ms"])
    return res


# ------------------------------------------------------------------------------------ memory

_SUBJECTS = ["fridge", "microwave", "block", "gripper", "tile", "crate", "truck", "robot", "door", "ball", "package",
             "hoist", "lamp", "drawer", "cup"]
_VERBS = ["close", "open", "stack", "paint", "carry", "heat", "lift", "charge", "clean", "lock", "deliver", "sort"]


def _synthetic(i: int, rnd: random.Random) -> str:
    s, v, o = rnd.choice(_SUBJECTS), rnd.choice(_VERBS), rnd.choice(_SUBJECTS)
    return f"for problems involving the {s} number {i}, {v} the {o} afterwards and keep the {s} safe"


def bench_memory(sizes: list[int], queries: int = 50, home: Path | None = None) -> list[dict[str, Any]]:
    """Fill a fresh embedded MemoryStore to each size and time ``recall(query, k=5)`` (embedding included)."""
    from tapas_mcp.memory.store import MemoryStore  # chromadb (heavy): only this section

    rnd = random.Random(7)
    out = []
    with tempfile.TemporaryDirectory(prefix="tapas-bench-memory-") as tmp:
        store = MemoryStore(path=(home or Path(tmp)) / "memory-bench", collection="bench")
        have = 0
        for n in sorted(sizes):
            t0 = time.perf_counter()
            batch = [(_synthetic(i, rnd), None, None) for i in range(have, n)]
            for j in range(0, len(batch), 2000):
                store.store_many(batch[j: j + 2000])
            have = n
            fill_s = time.perf_counter() - t0
            qs = [f"put the {rnd.choice(_SUBJECTS)} next to the {rnd.choice(_SUBJECTS)} and {rnd.choice(_VERBS)} it"
                  for _ in range(queries)]
            store.recall(qs[0], k=5)  # warm
            lat = []
            for q in qs:
                t = time.perf_counter()
                store.recall(q, k=5, include_below=True)
                lat.append(time.perf_counter() - t)
            out.append({"memories": store.count(), "fill_s": round(fill_s, 2), **_stats_ms(lat)})
        close = getattr(store, "close", None)
        if close:
            close()
    return out


# ------------------------------------------------------------------------------------ skills


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """pybullet writes to fd 1 from C: point fd 1 at stderr while the world runs."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def bench_skills(seeds: int, png_dir: Path | None = None) -> dict[str, Any]:
    """Worlds in this process: tabletop steps/s and seconds per pick / place (4-block colour tower),
    a 320x240 render, and the kitchen reference task (the paper's plan). PNGs go to ``png_dir``."""
    with _stdout_to_stderr():  # pybullet (heavy, writes to fd 1 from C): imported here, its output redirected
        from tapas_mcp.world.kitchen import KitchenWorld
        from tapas_mcp.world.tabletop import TabletopWorld
        from tapas_mcp.world.tasks import PAPER_TASK_PLAN

        w = TabletopWorld()
        try:
            w.reset("three_blocks", 0)
            t = time.perf_counter()
            n0 = w.steps
            w.step(2400)
            idle = (w.steps - n0) / (time.perf_counter() - t)
            picks, places, towers = [], [], []
            steps = 0
            walls = 0.0
            order = ["yellow", "blue", "green", "red"]
            for seed in range(seeds):
                w.reset("colours", seed)
                t_tower = time.perf_counter()
                for lower, upper in itertools.pairwise(order):
                    for skill, args, bucket in (("pick", [upper], picks), ("place", [upper, lower], places)):
                        r = w.execute(skill, args)
                        if not r.success:
                            raise RuntimeError(f"seed {seed}: {skill}{args} failed: {r.error} {r.observation}")
                        bucket.append(r.metrics.wall_s)
                        steps += r.metrics.sim_steps
                        walls += r.metrics.wall_s
                towers.append(time.perf_counter() - t_tower)
            t = time.perf_counter()
            for _ in range(5):
                png = w.render_png()
            render_s = (time.perf_counter() - t) / 5
            if png_dir is not None:
                png_dir.mkdir(parents=True, exist_ok=True)
                (png_dir / "colour_tower.png").write_bytes(png)
        finally:
            w.close()
        k = KitchenWorld()
        try:
            k.reset("default", 0)
            t = time.perf_counter()
            for skill, args in PAPER_TASK_PLAN:
                r = k.execute(skill, args)
                if not r.success:
                    raise RuntimeError(f"kitchen: {skill}{args} failed: {r.error} {r.observation}")
            kitchen_s = time.perf_counter() - t
            if png_dir is not None:
                (png_dir / "kitchen_task.png").write_bytes(k.render_png())
        finally:
            k.close()
    pp = [a + b for a, b in zip(picks, places)]
    return {"seeds": seeds, "idle_steps_per_s": round(idle), "skill_steps_per_s": round(steps / walls) if walls else None,
            "steps_per_skill": round(steps / len(picks + places)) if picks else None,
            "pick_s": {"mean": round(statistics.mean(picks), 3), "p95": round(pct(picks, .95), 3), "n": len(picks)},
            "place_s": {"mean": round(statistics.mean(places), 3), "p95": round(pct(places, .95), 3), "n": len(places)},
            "pick_and_place_s": {"mean": round(statistics.mean(pp), 3), "p95": round(pct(pp, .95), 3)},
            "tower4_s_mean": round(statistics.mean(towers), 2), "render_320x240_ms": round(render_s * 1e3, 1),
            "kitchen_task_s": round(kitchen_s, 3), "kitchen_task_skills": len(PAPER_TASK_PLAN),
            "idle_over_skill_steps": _ratio(idle, steps / walls) if walls else None}


# ------------------------------------------------------------------------------------ report


def _lines(report: dict[str, Any]) -> list[str]:
    """The human summary: one block per section, ratios first."""
    hw, v = report["hardware"], report["versions"]
    out = [(f"machine: {hw['cpu']}, {hw['cores']} cores ({hw['usable_cores']} usable), {hw['ram_gb']} GB RAM, "
           f"{hw['machine']}, Linux {hw['kernel']}"),
           "versions: " + ", ".join(f"{k} {val}" for k, val in v.items() if val),
           f"load average (1/5/15 min) at start: {hw['load_avg_start']}, at end: {report.get('load_avg_end')}",
           f"mode: {'quick' if report['quick'] else 'full'}; total {report.get('total_s')} s"]
    s = report["sections"]
    if "solve" in s:
        x = s["solve"]
        out += ["", (f"[solve] {x['problems']} LLM+P ground-truth problems, MCP over {x['transport']} vs the same "
                    f"planner called directly (solved by both: {x['solved_both']}; MCP valid {x['mcp_valid']}; "
                    f"load {x.get('load_avg')})"),
                (f"  direct   p50 {x['direct']['p50_s']:.3f} s  p95 {x['direct']['p95_s']:.3f} s  total "
                f"{x['direct']['total_s']:.1f} s"),
                f"  mcp      p50 {x['mcp']['p50_s']:.3f} s  p95 {x['mcp']['p95_s']:.3f} s  total {x['mcp']['total_s']:.1f} s",
                (f"  overhead p50 {x['overhead']['p50_ms']:.0f} ms  p95 {x['overhead']['p95_ms']:.0f} ms  "
                f"mean {x['overhead']['mean_ms']:.0f} ms;  ratio of medians {x['ratio_of_medians']}x, "
                f"of totals {x['ratio_of_totals']}x, median of the per-problem ratios {x.get('median_ratio')}x")]
        if "overhead_first_choice" in x:
            a, b = x["overhead_first_choice"], x["overhead_portfolio_second"]
            out.append(f"  overhead where the first choice won (n={a['n']}): p50 {a['p50_ms']:.0f} ms p95 "
                       f"{a['p95_ms']:.0f} ms; where {b['planner']} won after the {b['stagger_s']:g} s stagger "
                       f"(n={b['n']}): p50 {b['p50_ms']:.0f} ms p95 {b['p95_ms']:.0f} ms")
        for dn, dd in x["per_domain"].items():
            out.append(f"    {dn:12s} {dd['solved_both']}/{dd['problems']}  mcp {dd['mcp_total_s']:.1f} s  "
                       f"direct {dd['direct_total_s']:.1f} s")
        missed = [f"{r['domain']} {r['problem']} (mcp {r['mcp_status']}, direct {r['direct_status']}, "
                  f"{r['mcp_s']:.0f} s)" for r in x["rows"] if "solved" not in (r["mcp_status"], r["direct_status"])
                  or r["mcp_status"] != r["direct_status"]]
        if missed:
            out.append(f"  not solved by both within the timeout: {'; '.join(missed)}")
    if "sandbox" in s:
        x = s["sandbox"]
        out += ["", f"[sandbox] job {x['kind']}, mode {x['mode']}, layers {','.join(x['layers'])} (load {x.get('load_avg')})",
                f"  zygote fork  p50 {x['zygote']['p50_ms']:.1f} ms  p95 {x['zygote']['p95_ms']:.1f} ms  (n={x['zygote']['n']})",
                f"  fresh proc.  p50 {x['fresh']['p50_ms']:.1f} ms  p95 {x['fresh']['p95_ms']:.1f} ms  (n={x['fresh']['n']})",
                f"  fresh / zygote (p50): {x['fresh_over_zygote_p50']}x"]
    if "stdio" in s:
        x = s["stdio"]
        out += ["", (f"[stdio] cheap tool round trips (load {x.get('load_avg')}); connect: stdio "
                    f"{x['stdio']['connect_s']} s, in-process {x['inprocess']['connect_s']} s; first list_skills "
                    f"(world process start) {x['stdio']['list_skills_first_s']} s")]
        for tool in ("get_workspace", "list_skills"):
            a, b = x["stdio"][tool], x["inprocess"][tool]
            out.append(f"  {tool:13s} stdio p50 {a['p50_ms']:.2f} ms p95 {a['p95_ms']:.2f} ms | in-process p50 "
                       f"{b['p50_ms']:.2f} ms p95 {b['p95_ms']:.2f} ms | ratio {x[tool + '_stdio_over_inprocess_p50']}x")
    if "memory" in s:
        rows = s["memory"]["rows"]
        out += ["", f"[memory] MemoryStore.recall(k=5), embedding included (load {s['memory'].get('load_avg')})"]
        for r in rows:
            out.append(f"  {r['memories']:6d} entries  p50 {r['p50_ms']:.1f} ms  p95 {r['p95_ms']:.1f} ms  "
                       f"(fill {r['fill_s']} s)")
        if len(rows) > 1:
            out.append(f"  largest / smallest (p50): {_ratio(rows[-1]['p50_ms'], rows[0]['p50_ms'])}x for "
                       f"{rows[-1]['memories'] // max(1, rows[0]['memories'])}x the entries")
    if "skills" in s:
        x = s["skills"]
        out += ["", f"[skills] tabletop world in process, {x['seeds']} seed(s) (load {x.get('load_avg')})",
                (f"  sim steps/s idle {x['idle_steps_per_s']:,}  during skills {x['skill_steps_per_s']:,} "
                f"({x['steps_per_skill']} steps per skill); idle / skills {x['idle_over_skill_steps']}x"),
                (f"  pick {x['pick_s']['mean']:.3f} s (p95 {x['pick_s']['p95']:.3f})  place {x['place_s']['mean']:.3f} s "
                f"(p95 {x['place_s']['p95']:.3f})  pick-and-place {x['pick_and_place_s']['mean']:.3f} s; "
                f"4-block tower {x['tower4_s_mean']} s"),
                (f"  render 320x240 {x['render_320x240_ms']} ms; kitchen paper task ({x['kitchen_task_skills']} skills) "
                f"{x['kitchen_task_s']} s")]
    if "execution" in s:
        out += ["", *execution.lines(s["execution"])]
    for name, err in report.get("errors", {}).items():
        out += ["", f"[{name}] FAILED: {err}"]
    return out


def _ratio_rows(report: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    s = report["sections"]
    rows = []
    if "solve" in s:
        x = s["solve"]
        rows.append((f"solve p50, MCP ({x['transport']}) vs direct planner, {x['solved_both']} problems",
                     f"{x['mcp']['p50_s']:.3f} s", f"{x['direct']['p50_s']:.3f} s", f"{x['ratio_of_medians']}x"))
        rows.append(("solve p95, MCP vs direct", f"{x['mcp']['p95_s']:.3f} s", f"{x['direct']['p95_s']:.3f} s",
                     f"{_ratio(x['mcp']['p95_s'], x['direct']['p95_s'])}x"))
        rows.append(("solve overhead per problem p50 / p95", (f"{x['overhead']['p50_ms']:.0f} / "
                     f"{x['overhead']['p95_ms']:.0f} ms"), "", f"totals {x['ratio_of_totals']}x"))
    if "sandbox" in s:
        x = s["sandbox"]
        rows.append((f"sandbox job p50 ({x['kind']}), zygote fork vs fresh process", f"{x['zygote']['p50_ms']:.1f} ms",
                     f"{x['fresh']['p50_ms']:.1f} ms", (f"{_ratio(x['zygote']['p50_ms'], x['fresh']['p50_ms'])}x "
                     f"(fresh {x['fresh_over_zygote_p50']}x slower)")))
    if "stdio" in s:
        x = s["stdio"]
        for tool in ("get_workspace", "list_skills"):
            rows.append((f"{tool} round trip p50 / p95, stdio vs in-process",
                         f"{x['stdio'][tool]['p50_ms']:.2f} / {x['stdio'][tool]['p95_ms']:.2f} ms",
                         f"{x['inprocess'][tool]['p50_ms']:.2f} / {x['inprocess'][tool]['p95_ms']:.2f} ms",
                         f"{x[tool + '_stdio_over_inprocess_p50']}x"))
    if "memory" in s and s["memory"]["rows"]:
        r = s["memory"]["rows"]
        rows.append((f"memory recall p50 / p95, {r[-1]['memories']} vs {r[0]['memories']} entries",
                     f"{r[-1]['p50_ms']:.1f} / {r[-1]['p95_ms']:.1f} ms", f"{r[0]['p50_ms']:.1f} / {r[0]['p95_ms']:.1f} ms",
                     f"{_ratio(r[-1]['p50_ms'], r[0]['p50_ms'])}x"))
    if "skills" in s:
        x = s["skills"]
        rows.append(("tabletop sim steps/s, during skills vs idle", f"{x['skill_steps_per_s']:,}",
                     f"{x['idle_steps_per_s']:,}", f"{_ratio(x['skill_steps_per_s'], x['idle_steps_per_s'])}x"))
        rows.append(("pick-and-place (s, mean / p95)", (f"{x['pick_and_place_s']['mean']:.3f} / "
                     f"{x['pick_and_place_s']['p95']:.3f}"), "", ""))
    return rows


def render_markdown(report: dict[str, Any]) -> str:
    """A ratio table, then the full summary (machine, versions, load, per-section detail)."""
    out = ["# bench system", "", f"{report.get('date', '')}; {'quick' if report['quick'] else 'full'} run", "",
           "| measure | ours | baseline | ratio |", "|---|---:|---:|---:|"]
    out += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in _ratio_rows(report)]
    out += ["", "```", *_lines(report), "```", ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------ CLI


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tapas-mcp bench system", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", help=f"comma-separated sections ({', '.join(SECTIONS)}; default all)")
    ap.add_argument("--quick", action="store_true", help="CI-sized run of every section (~1 min)")
    ap.add_argument("--domains", help="solve: comma-separated LLM+P domains (default all 7)")
    ap.add_argument("--limit", type=int, help="solve: problems per domain (default 20 = all 140)")
    ap.add_argument("--transport", choices=["stdio", "inprocess"], default="stdio", help="solve: MCP transport")
    ap.add_argument("--timeout", type=float, default=120.0, help="solve: planner timeout per problem (s)")
    ap.add_argument("--jobs", type=int, help="sandbox: jobs per path (default 30)")
    ap.add_argument("--kind", default="up_selftest", help="sandbox: job kind (ping, up_selftest, build_model)")
    ap.add_argument("--calls", type=int, help="stdio: calls per tool (default 50)")
    ap.add_argument("--memory", type=int, nargs="*", help="memory: sizes (default 1000 10000)")
    ap.add_argument("--seeds", type=int, help="skills: seeds (default 5)")
    ap.add_argument("--out", default="bench-out/system", help="output directory (system.json, system.md)")
    ap.add_argument("--json", action="store_true", help="print the JSON report instead of the summary")
    return ap


def run(args: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    only = [x.strip() for x in args.only.split(",")] if args.only else list(SECTIONS)
    bad = [x for x in only if x not in SECTIONS]
    if bad:
        raise BenchError(f"unknown section(s) {', '.join(bad)}", hint=f"known: {', '.join(SECTIONS)}")
    q = args.quick
    domains = [d.strip() for d in args.domains.split(",")] if args.domains else (
        ["blocksworld", "grippers"] if q else list(LLMP_DOMAINS))
    unknown = [d for d in domains if d not in LLMP_DOMAINS]
    if unknown:
        raise BenchError(f"unknown domain(s) {', '.join(unknown)}", hint=f"known: {', '.join(LLMP_DOMAINS)}")
    for name, v in (("--limit", args.limit), ("--jobs", args.jobs), ("--calls", args.calls), ("--seeds", args.seeds)):
        if v is not None and v < 1:
            raise BenchError(f"{name} must be >= 1")
    if any(n < 1 for n in args.memory or []):
        raise BenchError("--memory sizes must be >= 1")
    if "solve" in only and not llmp_dir().is_dir():
        raise BenchError(f"LLM+P ground truth not found at {llmp_dir()}", hint="set TAPAS_LLMP_DATA")
    report: dict[str, Any] = {"quick": q, "hardware": hardware(), "versions": versions(), "sections": {}, "errors": {}}
    t_all = time.perf_counter()
    plans: dict[str, Callable[[], Any]] = {
        "solve": lambda: asyncio.run(bench_solve(domains, args.limit or (1 if q else None), transport=args.transport,
                                                 timeout_s=args.timeout, log=log)),
        "sandbox": lambda: bench_sandbox(args.jobs or (5 if q else 30), args.kind,
                                         fresh_jobs=(args.jobs or (2 if q else 30))),
        "stdio": lambda: asyncio.run(bench_stdio(args.calls or (10 if q else 50))),
        "memory": lambda: {"rows": bench_memory(args.memory or ([100, 300] if q else [1000, 10000]),
                                                queries=10 if q else 50)},
        "skills": lambda: bench_skills(args.seeds or (1 if q else 5), png_dir=Path(args.out)),
        "execution": lambda: asyncio.run(execution.bench_execution(args.seeds or (1 if q else 3), log=log,
                                                                   settings=load_settings())),
    }
    for name in only:
        log(f"[{name}] running (load {load_average()}) ...")
        t = time.perf_counter()
        try:
            res = plans[name]()
        except Exception as exc:  # noqa: BLE001 - one failing section must not hide the others
            report["errors"][name] = f"{type(exc).__name__}: {str(exc)[:400]}"
            log(f"[{name}] failed: {report['errors'][name]}")
            continue
        res["load_avg"] = load_average()
        res["elapsed_s"] = round(time.perf_counter() - t, 1)
        report["sections"][name] = res
        log(f"[{name}] done in {res['elapsed_s']} s")
    report["load_avg_end"] = load_average()
    report["total_s"] = round(time.perf_counter() - t_all, 1)
    report["date"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    return report


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    try:
        report = run(args, log)
    except BenchError as exc:
        return exc.report("tapas-mcp bench system")
    out = Path(args.out)
    atomic_write_json(out / "system.json", report)
    atomic_write_text(out / "system.md", render_markdown(report))
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print("\n".join(_lines(report)))
        print(f"\n(JSON and Markdown in {out}/system.json, {out}/system.md)")
    return 1 if report["errors"] else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
