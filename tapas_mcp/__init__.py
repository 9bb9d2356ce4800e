"""TAPAS-MCP: Task-based Adaptation and Planning using AgentS, as an MCP tool server.

Layers (each imports only its own package and the ones below it; docs/ARCHITECTURE.md,
enforced by tests/test_layering.py):

    cli
      -> server (the only package importing ``mcp``)
      -> ops (plain functions behind each tool; ``ops.runtime.Runtime`` is the composition root)
      -> agents · rag · memory · world · planning
      -> llm · workspaces
      -> config · errors · results

The harness (``tapas_mcp.bench``, ``tapas_bench``) sits outside, above them all.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
