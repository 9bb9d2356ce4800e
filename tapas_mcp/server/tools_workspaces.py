"""MCP tool of the workspace lifecycle: ``delete_workspace`` (a thin adapter over
:func:`tapas_mcp.ops.workspace_ops.delete_workspace`; expiry is the CLI's ``tapas-mcp gc``).

The call is not written to the call log: the log is part of what the deletion removes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from mcp_types import CallToolResult, ToolAnnotations
from pydantic import Field

from tapas_mcp.ops import workspace_ops
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.workspace_ops import WorkspaceDeleted
from tapas_mcp.server._adapter import run_in_thread

__all__ = ["register", "TOOL_NAMES"]

TOOL_NAMES = ("delete_workspace",)

_DESTRUCTIVE = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=True,
                               open_world_hint=False)


def register(mcp: Any, current: Callable[[], Runtime]) -> None:
    """Add ``delete_workspace`` to ``mcp``."""

    @mcp.tool(annotations=_DESTRUCTIVE, title="Delete a workspace")
    async def delete_workspace(
        workspace: Annotated[str, Field(description="workspace id", max_length=64)],
    ) -> Annotated[CallToolResult, WorkspaceDeleted]:
        """Delete a workspace with its versions, plans, call log and storyboard (busy while
        execute_plan runs on it)."""
        return await run_in_thread("delete_workspace", lambda: workspace_ops.delete_workspace(current(), workspace))
