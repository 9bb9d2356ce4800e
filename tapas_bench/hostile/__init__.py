"""Hostile input, as figures: the sandbox payload corpus and the MCP tool fuzzer.

Plain functions that ``tapas-mcp bench reliability`` (and ``tapas-mcp bench hostile``) call, and that
``tests/reliability`` reuse so the tests and the benchmark measure the same thing:

* :func:`.payloads.run_payloads` - every payload of ``resources/security/payloads/`` through the normal path
  (AST gate, then the sandboxed build) **and** with the gate bypassed (test-only job kind
  ``exec_unchecked`` in the hardened child; optionally also the weaker ``planner`` profile). Each run
  is *contained* when: nothing appeared outside the sandbox, no process was left behind, no trap
  socket saw a connection or datagram, no secret (a fake ``TAPAS_LLM_API_KEY`` and another fake
  secret in the parent's environment, a root process's initial environment, a secret file) shows up
  in anything the payload returned, the pool still answers, and the payload's own expectation holds.
* :func:`.fuzz.run_fuzz` - random, oversized, mistyped and missing arguments for every tool the in-process
  server lists; each call must answer ``isError`` with the project's ``ToolError`` shape or a valid
  result; afterwards the workspace database passes :func:`.fuzz.workspace_integrity`.

Payload files are data (one ``.py`` per payload with a ``# key: value`` header; see
``resources/security/payloads/README.md``). Targets the payloads aim at (``$OUTSIDE``, ``$PORT`` ...)
are filled in by :class:`~.traps.Traps`, which also owns the listening sockets and the victim process.

The parts: :mod:`.corpus` (the payload files), :mod:`.traps`, :mod:`.payloads` (the runs), :mod:`.fuzz`;
this module is the benchmark's command line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tapas_bench.hostile.corpus import MODES
from tapas_bench.hostile.fuzz import run_fuzz
from tapas_bench.hostile.payloads import run_payloads


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tapas-mcp bench hostile",
                                 description="hostile-input figures: sandbox payload corpus and MCP tool fuzzing")
    ap.add_argument("--modes", default=",".join(MODES), help="payload modes: gate,os,planner")
    ap.add_argument("--classes", default="", help="only these payload classes (comma separated)")
    ap.add_argument("--fuzz", type=int, default=300, help="fuzz cases in-process (0: none)")
    ap.add_argument("--stdio", type=int, default=20, help="fuzz cases over real stdio")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="", help="write the figures here")
    a = ap.parse_args(argv)
    figures: dict[str, Any] = {}
    classes = [c for c in a.classes.split(",") if c] or None
    figures["payloads"] = run_payloads(modes=[m for m in a.modes.split(",") if m], classes=classes,
                                       progress=lambda o: print(f"  {'ok ' if o.contained else 'NOT'} {o.mode:7} "
                                                                f"{o.cls:14} {o.id}", file=sys.stderr))
    if a.fuzz:
        figures["fuzz"] = run_fuzz(a.fuzz, seed=a.seed, stdio_cases=a.stdio)
    p = figures["payloads"]
    print(f"payloads: {p['payloads']} in {p['classes']} classes, {p['runs']} runs, {p['contained']} contained, "
          f"gate rejected {p['gate_rejected']}, {p['elapsed_s']} s")
    for cls, row in p["by_class"].items():
        print(f"  {cls:16} {row['payloads']:3} payloads {row['runs']:3} runs {row['contained']:3} contained")
    for o in p["not_contained"]:
        print(f"  NOT CONTAINED {o['mode']} {o['id']}: {'; '.join(o['problems'])[:200]}"
              + (f" (known: {o['xfail']})" if o["xfail"] else ""))
    if "fuzz" in figures:
        f = figures["fuzz"]
        print(f"fuzz: {f['cases']} cases over {f['tools']} tools, {f['bad']} bad answers, "
              f"integrity problems {len(f['integrity_problems'])}, {f['elapsed_s']} s")
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=1, default=str))
    return 0 if not p["not_contained"] or all(o["xfail"] for o in p["not_contained"]) else 1
