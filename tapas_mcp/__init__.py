"""TAPAS-MCP: Task-based Adaptation and Planning using AgentS, as an MCP tool server.

Layers (each imports only the ones before it):

    config / errors / results
      -> planning (UP only: sandbox, PDDL io, solve, validate)  ·  workspaces  ·  memory / rag  ·  world
      -> llm (backends)
      -> agents (generators, critic loop, debugger, translator, executor, validator)
      -> ops (plain functions behind each tool)
      -> server (the only package importing ``mcp``)  ·  cli
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
