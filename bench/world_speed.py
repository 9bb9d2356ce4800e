"""Thin wrapper: skill-world speed (moved to ``tapas-mcp bench system``).

    python bench/world_speed.py [--seeds 10] [--out /tmp/world_bench]

is ``tapas-mcp bench system --only skills ...`` (sim steps/s idle and during skills, seconds per pick
and place, a 320x240 render, the kitchen paper task; PNGs in --out). The world-process round trip
is part of ``--only stdio`` (list_skills). The measuring code lives in tapas_bench/system.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tapas_bench.system import main

if __name__ == "__main__":
    raise SystemExit(main(["--only", "skills", *sys.argv[1:]]))
