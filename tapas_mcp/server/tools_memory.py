"""MCP tools for procedural memory: ``store_memory``, ``recall_memory``, ``forget_memory`` and the
``tapas://memory`` resource (a listing).

Wiring (in :func:`tapas_mcp.server.app.build_server`): ``tools_memory.register(mcp, current)``;
``current()`` is the server's :class:`~tapas_mcp.ops.runtime.Runtime`, whose ``memory_store()`` is
the one store of the server (opened on first use; ``TAPAS_CHROMA_URL`` selects a Chroma server
instead of the embedded store under ``TAPAS_HOME``); the operations and result models are
:mod:`tapas_mcp.ops.memory_ops`. Like the other adapters: typed, described parameters; pydantic
results as structured content; every
:class:`~tapas_mcp.errors.TapasError` becomes ``isError: true`` with a structured error.
Embedding runs in a worker thread (never on the event loop).
"""

from __future__ import annotations

import json
import logging
from typing import Annotated, Callable

import anyio
from mcp.server import MCPServer
from mcp.server.mcpserver.exceptions import ResourceError
from mcp_types import CallToolResult, ToolAnnotations
from pydantic import BaseModel, Field

from tapas_mcp.errors import TapasError
from tapas_mcp.ops import memory_ops
from tapas_mcp.ops.memory_ops import MAX_DETAILS, MAX_SUMMARY, MemoryForgotten, MemoryRecall, MemoryStored
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server._adapter import run_in_thread

__all__ = ["register"]

log = logging.getLogger("tapas_mcp.server.memory")

_READ_ONLY = ToolAnnotations(read_only_hint=True, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_APPEND = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=False)
_DELETE = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=True, open_world_hint=False)


async def _run(tool: str, fn: Callable[[], BaseModel]) -> CallToolResult:
    return await run_in_thread(tool, fn)


def register(mcp: MCPServer, current: Callable[[], Runtime]) -> None:
    """Add the memory tools and the ``tapas://memory`` resource to ``mcp``."""

    @mcp.tool(annotations=_APPEND, title="Store a procedural memory")
    async def store_memory(
        summary: Annotated[str, Field(description="the generalisable correction in one sentence, e.g. 'for problems involving the fridge, append a goal to close the fridge'; its condition clause is what new tasks are matched against", min_length=1, max_length=MAX_SUMMARY)],
        details: Annotated[str | None, Field(description="concrete content for the agent, e.g. the goal atom '(not (is_open fridge))'", max_length=MAX_DETAILS)] = None,
        scope: Annotated[str | None, Field(description="the agent it is for (goal_generator, initial_state_generator, domain_generator, ...); omit for every agent", max_length=64)] = None,
    ) -> Annotated[CallToolResult, MemoryStored]:
        """Remember a correction (typically from user feedback) so that agents apply it to future
        similar tasks. Stored with its embedding; survives restarts."""
        return await _run("store_memory", lambda: memory_ops.store(current(), summary, details, scope))

    @mcp.tool(annotations=_READ_ONLY, title="Show which memories a task would retrieve")
    async def recall_memory(
        query: Annotated[str, Field(description="a task description (as an agent would see it) or any text", min_length=1, max_length=20000)],
        k: Annotated[int, Field(description="how many memories to show", ge=1, le=50)] = 5,
        scope: Annotated[str | None, Field(description="only memories for this agent (and the global ones)", max_length=64)] = None,
    ) -> Annotated[CallToolResult, MemoryRecall]:
        """The k most similar memories with their cosine scores and whether each is above the
        retrieval threshold (TAPAS_MEMORY_THRESHOLD). Read-only: nothing is applied."""
        return await _run("recall_memory", lambda: memory_ops.recall(current(), query, k=k, scope=scope))

    @mcp.tool(annotations=_DELETE, title="Forget a memory")
    async def forget_memory(
        id: Annotated[str, Field(description="memory id from store_memory, recall_memory or tapas://memory", min_length=1, max_length=64)],  # noqa: A002
    ) -> Annotated[CallToolResult, MemoryForgotten]:
        """Delete a stored memory (for example one that agents keep applying wrongly)."""
        return await _run("forget_memory", lambda: memory_ops.forget(current(), id))

    @mcp.resource("tapas://memory", name="memory", mime_type="application/json",
                  description="all stored procedural memories (id, summary, details, scope, created_at), oldest first")
    async def list_memory() -> str:
        try:
            return await anyio.to_thread.run_sync(lambda: json.dumps(memory_ops.listing(current()), indent=1))
        except TapasError as exc:
            raise ResourceError(exc.message) from None
