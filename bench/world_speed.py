"""Benchmark of the skill worlds: sim steps per second and seconds per skill.

In process (the physics itself) and through the WorldManager (world process + JSON lines):

* idle steps/s (tabletop, nothing moving) and steps/s during skills;
* seconds per pick and per place (mean / p95 over seeds, colour tower of 4 blocks);
* a whole size-ordered tower and the kitchen task (paper plan) end to end;
* getCameraImage 320x240 TinyRenderer per PNG; world process start.

Usage: ``python bench/world_speed.py [--seeds 10] [--png-dir /tmp/world_bench]``
(pybullet's own banner goes to stderr; results go to stdout).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _p95(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(0.95 * (len(xs) - 1))))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--png-dir", default="/tmp/world_bench")
    a = ap.parse_args()
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # pybullet writes to fd 1 from C
    from tapas_mcp.world import WorldManager
    from tapas_mcp.world.kitchen import KitchenWorld
    from tapas_mcp.world.tasks import PAPER_TASK_PLAN as PAPER_PLAN
    from tapas_mcp.world.tabletop import TabletopWorld

    png_dir = Path(a.png_dir)
    png_dir.mkdir(parents=True, exist_ok=True)
    w = TabletopWorld()
    w.reset("three_blocks", 0)
    t = time.perf_counter()
    n0 = w.steps
    w.step(4800)
    idle = (w.steps - n0) / (time.perf_counter() - t)
    picks, places, steps, walls, towers = [], [], 0, 0.0, []
    order = ["yellow", "blue", "green", "red"]
    for seed in range(a.seeds):
        w.reset("colours", seed)
        t_tower = time.perf_counter()
        for lower, upper in zip(order, order[1:]):
            for skill, args, bucket in (("pick", [upper], picks), ("place", [upper, lower], places)):
                r = w.execute(skill, args)
                assert r.success, (seed, skill, args, r.error, r.observation)
                bucket.append(r.metrics.wall_s)
                steps += r.metrics.sim_steps
                walls += r.metrics.wall_s
        towers.append(time.perf_counter() - t_tower)
    t = time.perf_counter()
    for _ in range(10):
        png = w.render_png()
    render_s = (time.perf_counter() - t) / 10
    (png_dir / "colour_tower.png").write_bytes(png)
    w.close()

    k = KitchenWorld()
    kt = []
    for seed in range(3):
        k.reset("default", seed)
        t = time.perf_counter()
        for skill, args in PAPER_PLAN:
            r = k.execute(skill, args)
            assert r.success, (skill, r.error, r.observation)
        kt.append(time.perf_counter() - t)
    kfacts = k.facts()
    (png_dir / "kitchen_task.png").write_bytes(k.render_png())
    k.close()

    with WorldManager(quiet=True) as m:
        t = time.perf_counter()
        m.facts("tabletop")
        start_s = time.perf_counter() - t
        m.reset("tabletop", "sizes", 0)
        t = time.perf_counter()
        seq = [("pick", ["green"]), ("place", ["green", "blue"]), ("pick", ["red"]), ("place", ["red", "green"])]
        skill_wall = []
        for skill, args in seq:
            r, _ = m.execute("tabletop", skill, args)
            assert r.success
            skill_wall.append(r.metrics.wall_s)
        via_mgr = time.perf_counter() - t
        (png_dir / "size_tower.png").write_bytes(m.render_png("tabletop"))
        t = time.perf_counter()
        for _ in range(20):
            m.facts("tabletop")
        rtt = (time.perf_counter() - t) / 20

    p = lambda *xs: print(*xs, file=out)  # noqa: E731
    p(f"tabletop idle:               {idle:,.0f} sim steps/s")
    p(f"tabletop during skills:      {steps / walls:,.0f} sim steps/s ({steps / len(picks + places):.0f} steps per skill)")
    p(f"pick  (n={len(picks)}):          mean {statistics.mean(picks):.3f} s  p95 {_p95(picks):.3f} s")
    p(f"place (n={len(places)}):          mean {statistics.mean(places):.3f} s  p95 {_p95(places):.3f} s "
      f"(incl. settle + stability check)")
    p(f"4-block colour tower:        mean {statistics.mean(towers):.2f} s over {a.seeds} seeds")
    p(f"render 320x240 TinyRenderer: {render_s * 1000:.0f} ms")
    p(f"kitchen paper task (19 skills): mean {statistics.mean(kt):.3f} s; final {kfacts}")
    p(f"world process start:         {start_s:.2f} s; request round trip (facts) {rtt * 1000:.1f} ms")
    p(f"size tower via WorldManager: {via_mgr:.2f} s for 4 skills (in-world {sum(skill_wall):.2f} s)")
    p(f"PNGs: {png_dir}/colour_tower.png, size_tower.png, kitchen_task.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
