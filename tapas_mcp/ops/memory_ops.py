"""Procedural memory behind the tools ``store_memory``, ``recall_memory``, ``forget_memory`` and the
``tapas://memory`` listing: plain functions over the runtime's one store (``Runtime.memory_store()``,
opened on first use). Blocking (embedding): the server calls them in a worker thread.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from tapas_mcp.memory.store import MAX_DETAILS, MAX_SUMMARY, MemoryEntry, ScoredMemory
from tapas_mcp.ops.models import _Out
from tapas_mcp.ops.runtime import Runtime

__all__ = ["MAX_DETAILS", "MAX_SUMMARY", "MemoryStored", "MemoryRecall", "MemoryForgotten",
           "store", "recall", "forget", "listing"]

#: the listing of the ``tapas://memory`` resource reads at most this many memories
MAX_LISTED = 10000


class MemoryStored(_Out):
    id: str = Field(description="memory id, for forget_memory")
    entry: MemoryEntry
    count: int = Field(description="memories stored now")
    mode: str = Field(description="embedded (under TAPAS_HOME) or server (TAPAS_CHROMA_URL)")


class MemoryRecall(_Out):
    query: str
    threshold: float = Field(description="agents retrieve only memories scoring at least this (TAPAS_MEMORY_THRESHOLD)")
    memories: list[ScoredMemory] = Field(description="best first; above_threshold says whether an agent would retrieve it")
    retrieved: int = Field(description="how many are above the threshold")


class MemoryForgotten(_Out):
    id: str
    forgotten: MemoryEntry
    count: int


def store(rt: Runtime, summary: str, details: str | None = None, scope: str | None = None) -> MemoryStored:
    """Store one memory (with its embedding); ``InvalidInput`` for an empty or oversized summary."""
    s = rt.memory_store()
    mid = s.store(summary, details, scope)
    return MemoryStored(id=mid, entry=s.get(mid), count=s.count(), mode=s.mode)


def recall(rt: Runtime, query: str, *, k: int = 5, scope: str | None = None) -> MemoryRecall:
    """The ``k`` most similar memories, those below the retrieval threshold included (marked)."""
    s = rt.memory_store()
    hits = s.recall(query, k=k, scope=scope, include_below=True)
    return MemoryRecall(query=query, threshold=s.threshold, memories=hits, retrieved=sum(h.above_threshold for h in hits))


def forget(rt: Runtime, memory_id: str) -> MemoryForgotten:
    """Delete one memory; ``NotFound`` for an unknown id."""
    s = rt.memory_store()
    entry = s.forget(memory_id)
    return MemoryForgotten(id=memory_id, forgotten=entry, count=s.count())


def listing(rt: Runtime) -> dict[str, Any]:
    """Every stored memory, oldest first, with the store's count, threshold and mode (JSON-ready)."""
    s = rt.memory_store()
    return {"count": s.count(), "threshold": s.threshold, "mode": s.mode,
            "memories": [e.model_dump(mode="json") for e in s.list(limit=MAX_LISTED)]}
