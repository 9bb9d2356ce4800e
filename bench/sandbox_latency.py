"""Latency of sandboxed jobs: warm zygote fork vs a fresh interpreter per job.

Usage: python bench/sandbox_latency.py [--jobs 30] [--kind ping|up_selftest|build_model]
Prints p50 / p95 / max of the wall time per job as seen by the caller (``SandboxPool.run``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tapas_mcp.config import Settings  # noqa: E402
from tapas_mcp.planning.sandbox import SandboxPool  # noqa: E402

DOMAIN = """from unified_planning.shortcuts import *
Block = UserType("Block")
clear = Fluent("clear", BoolType(), b=Block)
pick = InstantaneousAction("pick", b=Block)
pick.add_precondition(clear(pick.parameter("b")))
pick.add_effect(clear(pick.parameter("b")), False)
problem = Problem("bench")
problem.add_fluent(clear, default_initial_value=False)
problem.add_action(pick)
"""


def payload(kind: str) -> dict:
    if kind == "build_model":
        return {"parts": [{"stage": "domain", "code": DOMAIN}], "stage": "domain"}
    return {}


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, round(q * (len(xs) - 1))))]


def bench(pool: SandboxPool, kind: str, n: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        pool.run(kind, payload(kind), profile="code", timeout_s=60)
    times = []
    for _ in range(n):
        t = time.perf_counter()
        pool.run(kind, payload(kind), profile="code", timeout_s=60)
        times.append(time.perf_counter() - t)
    return times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--jobs", type=int, default=30)
    ap.add_argument("--kind", default="up_selftest")
    args = ap.parse_args()
    settings = Settings(sandbox_workers=1)
    rows = []
    with SandboxPool(settings) as pool:
        rows.append(("zygote", bench(pool, args.kind, args.jobs, warmup=2)))
        layers = pool.report()
    with SandboxPool(settings, zygote=False) as pool:
        rows.append(("fresh", bench(pool, args.kind, args.jobs, warmup=0)))
    print(f"kind={args.kind} jobs={args.jobs} mode={layers.mode} layers={','.join(layers.layers)}")
    print(f"{'path':<8} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8} {'mean ms':>8}")
    for name, ts in rows:
        print(f"{name:<8} {pct(ts, .5) * 1e3:8.1f} {pct(ts, .95) * 1e3:8.1f} {max(ts) * 1e3:8.1f} "
              f"{statistics.mean(ts) * 1e3:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
