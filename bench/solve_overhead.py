"""Thin wrapper: `solve` through MCP vs the planner called directly (moved to ``tapas-mcp bench system``).

    python bench/solve_overhead.py [--domains blocksworld,grippers] [--limit 5] [--transport stdio|inprocess]

is ``tapas-mcp bench system --only solve ...``; the measuring code lives in tapas_bench/system.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tapas_bench.system import main

if __name__ == "__main__":
    raise SystemExit(main(["--only", "solve", *sys.argv[1:]]))
