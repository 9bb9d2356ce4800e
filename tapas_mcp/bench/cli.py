"""``tapas-mcp bench NAME [options]``: the benchmarks add this command to the product's CLI themselves.

pyproject.toml registers :func:`register` in the entry-point group ``tapas_mcp.commands``; the CLI
(:mod:`tapas_mcp.cli`) discovers it and never names the benchmarks. ``NAME`` is a key of
:data:`~tapas_mcp.bench.BENCHMARKS`; the rest of the command line goes to that module's ``main``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

from tapas_mcp.bench import BENCHMARKS, HARNESS

__all__ = ["register", "run"]


def register(commands: Any) -> None:
    """Add ``bench`` to the CLI's subcommands (``commands``: its ``add_subparsers()`` object)."""
    bench = commands.add_parser("bench", help=f"run a benchmark ({', '.join(BENCHMARKS)})",
                                description="Run a benchmark; 'tapas-mcp bench NAME --help' lists its options. "
                                            + " ".join(f"{k}: {v[1]}." for k, v in BENCHMARKS.items()))
    bench.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    bench.add_argument("bench_args", nargs=argparse.REMAINDER, help="options of that benchmark")
    bench.set_defaults(run=lambda args: run(args.name, args.bench_args))


def run(name: str, argv: list[str]) -> int:
    """Run benchmark ``name`` with ``argv``; a harness benchmark without the harness installed (a
    wheel) is exit 2 with what to do, not a traceback."""
    module_name = BENCHMARKS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name not in (module_name, HARNESS):
            raise
        if module_name.startswith(HARNESS + "."):
            print(f"tapas-mcp bench {name}: the test harness ({HARNESS}) is not installed; it is part of the "
                  "source checkout, not of the wheel.\nhint: git clone the repository, then "
                  "pip install -e '.[test]' and run tapas-mcp bench from there", file=sys.stderr)
        else:
            print(f"tapas-mcp bench {name}: not available in this version", file=sys.stderr)
        return 2
    return int(module.main(list(argv)) or 0)
