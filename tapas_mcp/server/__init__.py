"""MCP server layer (the only package that imports ``mcp``).

``build_server`` and ``AppContext`` (from :mod:`tapas_mcp.server.app`) are imported on first use:
the CLI checks an HTTP bind address with :func:`tapas_mcp.server.http.require_token` before it
imports ``mcp`` or anything heavy, so a refused start is refused at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["build_server", "AppContext"]

if TYPE_CHECKING:
    from tapas_mcp.server.app import AppContext, build_server


def __getattr__(name: str) -> Any:
    if name in __all__:
        from tapas_mcp.server import app  # lazy: app loads the mcp SDK; the CLI imports server.http without it

        return getattr(app, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
