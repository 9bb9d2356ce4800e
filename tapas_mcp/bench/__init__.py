"""Benchmarks: ``tapas-mcp bench llmp|mapping|report|adapt|startup|system|reliability|hostile``.

The top layer beside ``server`` and ``cli``: benchmarks drive the product through its plain
functions (``ops``) or over MCP, never the other way round. Each benchmark is a module here with
``main(argv: list[str]) -> int``; :data:`BENCHMARKS` maps the subcommand to its module.
"""

from __future__ import annotations

__all__ = ["BENCHMARKS"]

#: subcommand -> (module under tapas_mcp.bench, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "llmp": ("llmp", "the paper's LLM+P protocol (Table I) on any folder of LLM+P-layout domains, validated against ground truth"),
    "mapping": ("mapping", "the structural plan mapper's time per problem (target <= 1 s for 40-object problems)"),
    "report": ("report", "re-render the Markdown table and PNG chart of a benchmark from its JSON records"),
    "adapt": ("adapt", "the paper's novel-constraint experiment (Table III): colour/size/battery goals"),
    "startup": ("startup", "how soon the server answers initialize, side by side with a bare MCPServer"),
    "system": ("system", "our own costs side by side: MCP vs direct solve, sandbox, stdio, memory, skills"),
    "reliability": ("reliability", "hostile input, load, crash-restart and provider-fault figures"),
    "hostile": ("hostile", "the hostile-code corpus against live traps, and fuzzing of every MCP tool"),
}
