"""MCP server layer (the only package that imports ``mcp``)."""

from tapas_mcp.server.app import AppContext, build_server

__all__ = ["build_server", "AppContext"]
