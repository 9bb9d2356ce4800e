"""Procedural memory: generalisable corrections stored with their embeddings (paper §III-B).

A memory is a short ``summary`` (e.g. "for problems involving the fridge, append a goal to close
the fridge"), optional ``details`` (e.g. the goal atom to add) and an optional ``scope`` (an agent
name such as ``goal_generator``; empty = every agent). Recall scores are cosine similarities
(collection space ``cosine``; score = 1 - distance) between the query and the memory's *trigger*:
the condition clause of the summary ("for problems involving the fridge") when it starts with
for/when/if/whenever/in ... and a comma, else the whole summary (or an explicit ``trigger``).
A long query is also split into clauses (sentences, ``,``/``;``, "and then"/"then") and a memory's
score is its best score over the whole query and its clauses: a task mentions many things, and a
memory applies when one part of it matches the memory's condition.

Measured with all-MiniLM-L6-v2 against the trigger "for problems involving the fridge": the
clause "put the salmon in the fridge" 0.36 (the whole 3-clause task only 0.23); other planning
domains (blocks, grippers, floortile, depots) below 0.14; but other kitchen appliances are close
(microwave door 0.32, cooler 0.35) and a look-alike ("the fridge magnet box") scores 0.64. So the
threshold (default 0.3) only filters the clearly unrelated; the LLM judge of
:func:`tapas_mcp.memory.apply.apply_memories` declines look-alikes, saying why.

Durability and concurrency: the embedded store is a chromadb ``PersistentClient`` under
``<TAPAS_HOME>/chroma`` (survives restarts). Writes are serialised by a thread lock and an
``fcntl`` file lock, so threads and processes sharing the directory do not lose entries. With
``TAPAS_CHROMA_URL`` the store talks to a Chroma server instead (replicas share memory).

Settings (:class:`tapas_mcp.config.MemorySettings`): ``memory_threshold`` (default 0.3) - the
minimum score for a memory to be retrieved for an agent; ``memory_collection`` (default
``tapas_memory``).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import re
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Iterator

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.config import MemorySettings, Settings
from tapas_mcp.errors import ConfigError, InvalidInput, NotFound
from tapas_mcp.memory.chroma import ChromaServices, chroma_url, open_collection

__all__ = [
    "MemoryEntry",
    "ScoredMemory",
    "MemoryStore",
    "DEFAULT_THRESHOLD",
    "MAX_SUMMARY",
    "MAX_DETAILS",
    "trigger_of",
    "clauses_of",
]

log = logging.getLogger("tapas_mcp.memory")

DEFAULT_THRESHOLD = MemorySettings().threshold
_CLAUSES = re.compile(r"[.;!?\n]+|,|\b(?:and then|then|and|after that|afterwards)\b", re.I)
_TRIGGER = re.compile(r"^\s*((?:for|when|whenever|if|in)\b[^,.;:]{3,200}?)\s*[,;:]", re.I)
MAX_SUMMARY = 2000
MAX_DETAILS = 20000


class MemoryEntry(BaseModel):
    """One stored memory."""

    model_config = ConfigDict(extra="forbid")

    id: str
    summary: str = Field(description="the generalisable correction; this text is embedded and compared")
    details: str | None = Field(default=None, description="concrete content, e.g. the goal atom to add")
    scope: str | None = Field(default=None, description="agent the memory is for (None: every agent)")
    trigger: str | None = Field(default=None, description="the text that was embedded (condition clause)")
    created_at: float = Field(description="unix time")


class ScoredMemory(BaseModel):
    """A memory with its cosine similarity to a query."""

    model_config = ConfigDict(extra="forbid")

    entry: MemoryEntry
    score: float = Field(description="cosine similarity between the query and the memory summary")
    above_threshold: bool = Field(description="score >= the threshold: an agent would retrieve it")


def trigger_of(summary: str) -> str:
    """The condition clause of ``summary`` ("for problems involving the fridge"), else the summary."""
    m = _TRIGGER.match(summary)
    return m.group(1).strip() if m else summary.strip()


def clauses_of(query: str, limit: int = 12) -> list[str]:
    """``query`` followed by its clauses (at least 3 words each, at most ``limit``), deduplicated."""
    out = [query.strip()]
    for part in _CLAUSES.split(query):
        part = part.strip()
        if len(part.split()) >= 3 and part not in out:
            out.append(part)
    return out[: limit + 1]


def _entry(mid: str, doc: str | None, md: dict | None) -> MemoryEntry:
    md = md or {}
    return MemoryEntry(
        id=mid,
        summary=md.get("summary") or doc or "",
        details=md.get("details") or None,
        scope=md.get("scope") or None,
        trigger=doc or None,
        created_at=float(md.get("created_at") or 0.0),
    )


class MemoryStore:
    """Procedural memory over a chromadb collection (cosine, offline embeddings).

    ``MemoryStore(settings)`` uses the setting ``chroma_url`` when set, else ``<home>/chroma``;
    ``path=`` / ``url=`` override both. ``collection`` / ``threshold`` default to the settings
    ``memory_collection`` / ``memory_threshold``. Without settings (a ``path`` or ``url`` is then
    needed) the defaults of :class:`~tapas_mcp.config.MemorySettings` apply and no token is sent.
    ``services``: the owner's :class:`~tapas_mcp.memory.chroma.ChromaServices` (the runtime's: its
    client and embedding function are shared with the documentation index and closed with the
    runtime); without it the store opens its own and :meth:`close` closes them.
    """

    def __init__(
        self,
        settings: Settings | None = None,
        *,
        path: str | Path | None = None,
        url: str | None = None,
        collection: str | None = None,
        threshold: float | None = None,
        embedding_function: Any = None,
        services: ChromaServices | None = None,
    ) -> None:
        if settings is None and path is None and url is None:
            raise ConfigError("a MemoryStore needs the settings (or a path or URL)")
        mem = settings.memory if settings is not None else MemorySettings()
        self.url = url if url is not None else (None if path is not None else chroma_url(settings))
        if self.url:
            self.path = None
        else:
            self.path = Path(path) if path is not None else Path(settings.home) / "chroma"
        self.collection_name = collection or mem.collection
        self.threshold = mem.threshold if threshold is None else float(threshold)
        self._owned = services is None
        self._services = services if services is not None else ChromaServices()
        self._ef = embedding_function or self._services.embedding_function(settings)
        self._client = self._services.client(path=self.path, url=self.url,
                                             token=settings.chroma.token if settings is not None else None)
        self._coll = open_collection(self._client, self.collection_name, self._ef)
        self._tlock = threading.Lock()

    # -- locking ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def _write_lock(self) -> Iterator[None]:
        with self._tlock:
            if self.path is None:  # the server serialises writes itself
                yield
                return
            lock_path = self.path / ".tapas-memory.lock"
            with open(lock_path, "a+") as fh:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
                try:
                    yield
                finally:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_UN)

    # -- API -------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        """``server`` (HttpClient) or ``embedded`` (PersistentClient)."""
        return "server" if self.url else "embedded"

    def store(self, summary: str, details: str | None = None, scope: str | None = None, *, trigger: str | None = None) -> str:
        """Store a memory; returns its id (``mem_<hex>``). ``trigger``: the text to embed (default: :func:`trigger_of`)."""
        summary = (summary or "").strip()
        if not summary:
            raise InvalidInput("a memory needs a non-empty summary", hint="state the generalisable correction in one sentence")
        if len(summary) > MAX_SUMMARY:
            raise InvalidInput(f"memory summary is too long ({len(summary)} > {MAX_SUMMARY} characters)", hint="put the rest in details")
        if details and len(details) > MAX_DETAILS:
            raise InvalidInput(f"memory details are too long ({len(details)} > {MAX_DETAILS} characters)")
        mid = "mem_" + uuid.uuid4().hex[:16]
        md = {"summary": summary, "details": details or "", "scope": (scope or "").strip(), "created_at": time.time()}
        trig = (trigger or "").strip() or trigger_of(summary)
        embedding = self._embed([trig])
        with self._write_lock():
            self._coll.add(ids=[mid], documents=[trig], metadatas=[md], embeddings=embedding)
        log.info("memory stored: %s (%s)", mid, summary[:80])
        return mid

    def store_many(self, items: list[tuple[str, str | None, str | None]]) -> list[str]:
        """Store several ``(summary, details, scope)`` memories in one batch (bench, imports)."""
        if not items:
            return []
        ids = ["mem_" + uuid.uuid4().hex[:16] for _ in items]
        now = time.time()
        sums = [s.strip() for s, _, _ in items]
        docs = [trigger_of(s) for s in sums]
        mds = [{"summary": s, "details": d or "", "scope": (sc or "").strip(), "created_at": now} for s, (_, d, sc) in zip(sums, items)]
        embs = self._embed(docs)
        step = 1000
        with self._write_lock():
            for i in range(0, len(ids), step):
                self._coll.add(ids=ids[i : i + step], documents=docs[i : i + step], metadatas=mds[i : i + step], embeddings=embs[i : i + step])
        return ids

    def recall(
        self,
        query: str,
        k: int = 5,
        threshold: float | None = None,
        *,
        scope: str | None = None,
        include_below: bool = False,
        split: bool = True,
    ) -> list[ScoredMemory]:
        """The ``k`` most similar memories, best first.

        ``scope``: only memories for that agent or for every agent. Entries scoring below the
        threshold are dropped unless ``include_below`` (then flagged ``above_threshold=False``).
        ``split``: score = best over the query and its clauses (:func:`clauses_of`).
        """
        if not (query or "").strip():
            raise InvalidInput("recall needs a non-empty query")
        k = max(1, min(int(k), 100))
        thr = self.threshold if threshold is None else float(threshold)
        where = None
        if scope:
            where = {"scope": {"$in": ["", scope]}}
        n = self.count()
        if n == 0:
            return []
        queries = clauses_of(query) if split else [query.strip()]
        res = self._coll.query(
            query_embeddings=self._embed(queries),
            n_results=min(k, n),
            where=where,
            include=["documents", "metadatas", "distances"],
        )
        best: dict[str, tuple[float, str, dict]] = {}
        for qi in range(len(queries)):
            for mid, doc, md, dist in zip(res["ids"][qi], res["documents"][qi], res["metadatas"][qi], res["distances"][qi]):
                score = 1.0 - float(dist)
                if mid not in best or score > best[mid][0]:
                    best[mid] = (score, doc, md)
        ranked = sorted(best.items(), key=lambda kv: -kv[1][0])[:k]
        out: list[ScoredMemory] = []
        for mid, (score, doc, md) in ranked:
            score = round(score, 4)
            above = score >= thr
            if above or include_below:
                out.append(ScoredMemory(entry=_entry(mid, doc, md), score=score, above_threshold=above))
        return out

    def get(self, memory_id: str) -> MemoryEntry:
        """One memory by id (``NotFound`` when absent)."""
        res = self._coll.get(ids=[memory_id], include=["documents", "metadatas"])
        if not res["ids"]:
            raise NotFound(f"no memory {memory_id!r}", hint="list memories with the tapas://memory resource")
        return _entry(res["ids"][0], res["documents"][0], res["metadatas"][0])

    def forget(self, memory_id: str) -> MemoryEntry:
        """Delete a memory; returns what was deleted (``NotFound`` when absent)."""
        with self._write_lock():
            entry = self.get(memory_id)
            self._coll.delete(ids=[memory_id])
        log.info("memory forgotten: %s", memory_id)
        return entry

    def list(self, *, scope: str | None = None, limit: int = 1000, offset: int = 0) -> list[MemoryEntry]:
        """Stored memories, oldest first (``scope``: that agent's and the global ones)."""
        where = {"scope": {"$in": ["", scope]}} if scope else None
        res = self._coll.get(where=where, include=["documents", "metadatas"])
        entries = [_entry(i, d, m) for i, d, m in zip(res["ids"], res["documents"], res["metadatas"])]
        entries.sort(key=lambda e: (e.created_at, e.id))
        return entries[offset : offset + limit]

    def count(self) -> int:
        """How many memories are stored."""
        return int(self._coll.count())

    # -- helpers ---------------------------------------------------------------------------
    def _embed(self, texts: list[str]):
        return self._ef.encode(texts)

    def close(self) -> None:
        """Close the client when this store opened it (a runtime's services close with the runtime)."""
        if self._owned:
            self._services.close()
