"""Thin wrapper: sandbox job latency, warm zygote vs fresh process (moved to ``tapas-mcp bench system``).

    python bench/sandbox_latency.py [--jobs 30] [--kind ping|up_selftest|build_model]

is ``tapas-mcp bench system --only sandbox ...``; the measuring code lives in tapas_bench/system.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tapas_bench.system import main

if __name__ == "__main__":
    raise SystemExit(main(["--only", "sandbox", *sys.argv[1:]]))
