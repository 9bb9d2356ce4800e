"""Benchmark: `solve` through the MCP server vs calling the planner directly, on the same PDDL.

Side by side in one run (the machines are noisy): for each LLM+P ground-truth problem,

* direct  — in this (warm) process: our PDDL reader + the same planner, no server, no sandbox;
* mcp     — the `solve` tool through a real MCP client (in-process transport) -> workspace store ->
            sandboxed planner worker (fork of a warm zygote, wall-clock kill) -> validation.

Prints p50/p95 of both, the overhead (mcp - direct) and the ratio. Usage:

    python bench/solve_overhead.py [--domains blocksworld,grippers] [--limit 5] [--rounds 1]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
BENCH = REPO.parent / "shared" / "benchmarks" / "llmp"
DOMAINS = ["barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld"]


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, round(q * (len(xs) - 1))))]


def problems(domains: list[str], limit: int) -> list[tuple[str, str, str, str]]:
    out = []
    for d in domains:
        dom = (BENCH / d / "domain.pddl").read_text()
        for p in sorted((BENCH / d / "problems").glob("p*.pddl"))[:limit]:
            out.append((d, p.stem, dom, p.read_text()))
    return out


def direct(dom: str, prob: str) -> tuple[float, str]:
    from tapas_mcp.planning.pddl_io import parse_pddl
    from tapas_mcp.planning.solver import solve_problem

    t = time.perf_counter()
    up_problem = parse_pddl(dom, prob)
    res = solve_problem(up_problem, "auto", 120.0)
    return time.perf_counter() - t, res.status


async def via_mcp(cases, home: str) -> list[tuple[float, str]]:
    from mcp import Client

    from tapas_mcp.config import load_settings
    from tapas_mcp.server import build_server

    server = build_server(load_settings(env={}, home=home))
    out = []
    async with Client(server) as client:
        await client.call_tool("solve", {"domain_pddl": cases[0][2], "problem_pddl": cases[0][3]})  # warm-up
        for _, _, dom, prob in cases:
            t = time.perf_counter()
            res = await client.call_tool("solve", {"domain_pddl": dom, "problem_pddl": prob})
            status = (res.structured_content or {}).get("result", {}).get("status", "error")
            out.append((time.perf_counter() - t, status))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", default=",".join(DOMAINS))
    ap.add_argument("--limit", type=int, default=20, help="problems per domain")
    args = ap.parse_args()
    cases = problems(args.domains.split(","), args.limit)
    from tapas_mcp.planning._up import quiet_env

    quiet_env()
    direct(cases[0][2], cases[0][3])  # warm-up (imports, JIT of nothing, planner binaries in cache)
    d_times, m_times = [], []
    with tempfile.TemporaryDirectory() as home:
        mcp_res = asyncio.run(via_mcp(cases, home))
    for (dname, pname, dom, prob), (mt, mstatus) in zip(cases, mcp_res):
        dt, dstatus = direct(dom, prob)
        d_times.append(dt)
        m_times.append(mt)
        print(f"{dname:12s} {pname}  direct {dt:7.3f} s ({dstatus})   mcp {mt:7.3f} s ({mstatus})", flush=True)
    over = [m - d for m, d in zip(m_times, d_times)]
    print()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"problems: {len(cases)}   solved direct {sum(1 for _ in d_times)}")
    print(f"direct   p50 {pct(d_times, .5):.3f} s   p95 {pct(d_times, .95):.3f} s   total {sum(d_times):.1f} s")
    print(f"mcp      p50 {pct(m_times, .5):.3f} s   p95 {pct(m_times, .95):.3f} s   total {sum(m_times):.1f} s")
    print(f"overhead p50 {pct(over, .5) * 1000:.0f} ms   p95 {pct(over, .95) * 1000:.0f} ms   "
          f"ratio of medians {pct(m_times, .5) / pct(d_times, .5):.2f}x   "
          f"ratio of totals {sum(m_times) / sum(d_times):.2f}x")
    print(f"mean overhead {statistics.mean(over) * 1000:.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
