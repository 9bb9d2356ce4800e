"""Benchmarks: ``tapas-mcp bench llmp|mapping|judge|report|adapt|flaws|startup`` (product) and ``system|reliability|hostile|replicas`` (harness).

The top layer beside ``server`` and ``cli``: benchmarks drive the product through its plain
functions (``ops``) or over MCP, never the other way round. Each benchmark is a module with
``main(argv: list[str]) -> int``; :data:`BENCHMARKS` maps the subcommand to it. The paper's
benchmarks live here and ship in the wheel; the test harness (our own costs, hostile input,
reliability) is the top-level ``tapas_bench`` package of a source checkout (:data:`HARNESS`).
The ``bench`` command is added to the CLI by :func:`tapas_mcp.bench.cli.register` (an entry point
of the group ``tapas_mcp.commands``): the CLI does not import this package.
"""

from __future__ import annotations

__all__ = ["BENCHMARKS", "HARNESS"]

#: the package of the benchmarks that need a source checkout (not in the wheel)
HARNESS = "tapas_bench"

#: subcommand -> (module, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "llmp": ("tapas_mcp.bench.llmp.cli", "the paper's LLM+P protocol (Table I) on any folder of LLM+P-layout domains, validated against ground truth"),
    "mapping": ("tapas_mcp.bench.mapping", "the structural plan mapper's time per problem (target <= 1 s for 40-object problems)"),
    "judge": ("tapas_mcp.bench.judge", "judge one plan of any model against an LLM+P-layout ground truth: names -> structure -> steps (no LLM)"),
    "report": ("tapas_mcp.bench.report", "re-render the Markdown table and PNG chart of a benchmark from its JSON records"),
    "adapt": ("tapas_mcp.bench.adapt", "the paper's novel-constraint experiment (Table III): colour/size/battery goals"),
    "flaws": ("tapas_mcp.bench.flaws", "planted domain flaws: is the flawed step, with its simulated changes, in the intent checker's input (scripted; the real-model figure is bench llmp's)"),
    "startup": ("tapas_mcp.bench.startup", "how soon the server answers initialize, side by side with a bare MCPServer"),
    "system": (f"{HARNESS}.system", "our own costs side by side: MCP vs direct solve, sandbox, stdio, memory, skills"),
    "reliability": (f"{HARNESS}.reliability", "hostile input, load, crash-restart and provider-fault figures"),
    "hostile": (f"{HARNESS}.hostile", "the hostile-code corpus against live traps, and fuzzing of every MCP tool"),
    "replicas": (f"{HARNESS}.replicas", "deploy/local.sh's replicas behind HAProxy: cheap calls and solves with 1 and 2 replicas, PostgreSQL vs SQLite"),
}
