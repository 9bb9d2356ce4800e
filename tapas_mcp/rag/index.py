"""The UP documentation index: chromadb (cosine, offline embeddings) + a BM25 keyword index, fused.

Error messages are full of identifiers (``add_effect``, ``UPTypeError``, ``FluentExp``) that a
sentence-embedding model blurs, while paraphrased symptoms ("the planner says unsolvable") need
the embedding. :class:`Retriever` therefore ranks with both and fuses the two rankings by
reciprocal rank (weights :data:`DENSE_WEIGHT` / :data:`BM25_WEIGHT`), with a small prior for the
project's cookbook (error -> cause -> fix recipes) over raw API docstrings.

Embedding ~700 passages costs ~30 s on a loaded 2-core CPU, so vectors are cached by the sha1
of (model name, embedded text): ``resources/corpus/vectors.npz`` ships the vectors for the corpus
of the pinned UP version (regenerate with :func:`write_shipped_vectors` after a UP upgrade), and
``<TAPAS_HOME>/rag/vectors.npz`` keeps what was embedded locally. Only passages whose text
changed (a new UP version, a cookbook edit) are embedded again.

The index lives in ``<TAPAS_HOME>/rag`` (an embedded chromadb, even when memory uses a Chroma
server: the corpus is derived data, each replica builds its own). It is built at first use or by
:func:`build_index` (with a progress callback) and rebuilt when the corpus fingerprint changes
(UP version, cookbook edits).
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
import sys
import time

import numpy as np
from collections import Counter
from pathlib import Path
from typing import Any, Callable

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp import _data
from tapas_mcp.config import Settings
from tapas_mcp.errors import ConfigError
from tapas_mcp.memory.chroma import ChromaServices
from tapas_mcp.rag.corpus import Passage, corpus, corpus_fingerprint, up_version
from tapas_mcp.vocab import tokens

__all__ = ["Hit", "Retriever", "build_index", "ProgressCallback", "tokenize", "embed_text", "write_shipped_vectors", "SHIPPED_VECTORS"]

log = logging.getLogger("tapas_mcp.rag")

ProgressCallback = Callable[[float, str], None]

DENSE_WEIGHT = 1.0
BM25_WEIGHT = 1.0
COOKBOOK_PRIOR = 1.3  # multiplies a cookbook passage's fused score
RRF_K = 20
CANDIDATES = 40
COLLECTION_PREFIX = "up_docs_"
BATCH = 64
EMBED_API_CHARS = 200
EMBED_COOKBOOK_CHARS = 600

_STOP = set(
    "a an the of to in on for is are was be by with as at or and not no it its this that from "
    "but if then than do does did can cannot has have had must only use used using your you".split()
)


def tokenize(text: str) -> list[str]:
    """Lower-case word tokens; identifiers also yield their parts (``add_fluent`` -> add_fluent, add, fluent;
    ``UPTypeError`` -> uptypeerror, up, type, error: the words of :func:`tapas_mcp.vocab.tokens`)."""
    out: list[str] = []
    for raw in re.findall(r"[A-Za-z_][A-Za-z0-9_]*|\d+", text):
        low = raw.lower()
        if low not in _STOP and len(low) > 1:
            out.append(low)
        parts = tokens(raw)
        if len(parts) > 1:
            out.extend(p for p in parts if len(p) > 1 and p not in _STOP)
    return out


class _BM25:
    def __init__(self, docs: list[list[str]], k1: float = 1.4, b: float = 0.75) -> None:
        self.k1, self.b = k1, b
        self.tf = [Counter(d) for d in docs]
        self.len = [len(d) for d in docs]
        self.avg = (sum(self.len) / len(docs)) if docs else 1.0
        df: Counter = Counter()
        for c in self.tf:
            df.update(c.keys())
        n = len(docs)
        self.idf = {t: math.log(1 + (n - f + 0.5) / (f + 0.5)) for t, f in df.items()}

    def top(self, query: list[str], k: int) -> list[tuple[int, float]]:
        q = Counter(query)
        scores: list[tuple[int, float]] = []
        for i, tf in enumerate(self.tf):
            s = 0.0
            norm = self.k1 * (1 - self.b + self.b * self.len[i] / self.avg)
            for t, qn in q.items():
                f = tf.get(t)
                if f:
                    s += self.idf[t] * f * (self.k1 + 1) / (f + norm) * (1 + 0.2 * (qn - 1))
            if s > 0:
                scores.append((i, s))
        scores.sort(key=lambda x: -x[1])
        return scores[:k]


class Hit(BaseModel):
    """A retrieved passage with its fused score and the two rank positions (0-based, None: not ranked)."""

    model_config = ConfigDict(extra="forbid")

    id: str
    title: str
    text: str
    source: str
    score: float
    dense_rank: int | None = None
    bm25_rank: int | None = None
    cosine: float | None = Field(default=None, description="embedding similarity of query and passage")


class Retriever:
    """Hybrid retrieval over the corpus. Build with :func:`build_index`; ``ef`` embeds the queries
    (the index's embedding function). :meth:`close` closes the chromadb services the index opened
    for itself (none when the caller passed its own)."""

    def __init__(self, passages: list[Passage], collection, fingerprint: str, ef: Any,
                 owned: Any = None) -> None:
        self.passages = passages
        self.by_id = {p.id: i for i, p in enumerate(passages)}
        self.collection = collection
        self.fingerprint = fingerprint
        self.bm25 = _BM25([tokenize(p.title + " " + p.text) for p in passages])
        self.ef = ef
        self._owned = owned

    def close(self) -> None:
        if self._owned is not None:
            self._owned.close()

    def __len__(self) -> int:
        return len(self.passages)

    def search(self, query: str, k: int = 3, *, source: str | None = None) -> list[Hit]:
        """The ``k`` best passages for ``query`` (an error message, a symptom, a question)."""
        query = (query or "").strip()
        if not query:
            return []
        n = min(CANDIDATES, len(self.passages))
        where = {"source": source} if source else None
        res = self.collection.query(
            query_embeddings=self.ef.encode([query[:4000]]),
            n_results=n,
            where=where,
            include=["distances"],
        )
        dense = [(self.by_id[i], 1.0 - d) for i, d in zip(res["ids"][0], res["distances"][0]) if i in self.by_id]
        sparse = self.bm25.top(tokenize(query), n * 3)
        if source:
            sparse = [(i, s) for i, s in sparse if self.passages[i].source == source]
        sparse = sparse[:n]
        fused: dict[int, float] = {}
        d_rank = {i: r for r, (i, _) in enumerate(dense)}
        s_rank = {i: r for r, (i, _) in enumerate(sparse)}
        cos = dict(dense)
        for i, r in d_rank.items():
            fused[i] = fused.get(i, 0.0) + DENSE_WEIGHT / (RRF_K + r + 1)
        for i, r in s_rank.items():
            fused[i] = fused.get(i, 0.0) + BM25_WEIGHT / (RRF_K + r + 1)
        for i in fused:
            if self.passages[i].source == "cookbook":
                fused[i] *= COOKBOOK_PRIOR
        best = sorted(fused.items(), key=lambda kv: -kv[1])[:k]
        out = []
        for i, sc in best:
            p = self.passages[i]
            out.append(
                Hit(id=p.id, title=p.title, text=p.text, source=p.source, score=round(sc, 5),
                    dense_rank=d_rank.get(i), bm25_rank=s_rank.get(i),
                    cosine=None if i not in cos else round(cos[i], 4))
            )
        return out


def embed_text(p: Passage) -> str:
    """What gets embedded: the head of a passage (BM25 sees all of it). Embedding is the cost of
    indexing (~0.4 ms per token on a loaded 2-core CPU), and the head carries the signature and the
    error text: API passages embed ``EMBED_API_CHARS``, cookbook passages ``EMBED_COOKBOOK_CHARS``."""
    limit = EMBED_COOKBOOK_CHARS if p.source == "cookbook" else EMBED_API_CHARS
    return p.text[:limit]


SHIPPED_VECTORS = _data.resources("corpus", "vectors.npz")
VECTORS_FILE = "vectors.npz"


def _vkey(text: str) -> str:
    from tapas_mcp.memory.embeddings import EMBEDDING_NAME  # lazy: embeddings loads chromadb, onnxruntime (~700 ms)

    return hashlib.sha1(f"{EMBEDDING_NAME}\0{text}".encode()).hexdigest()


def load_vectors(path: Path) -> dict[str, np.ndarray]:
    """A vector cache (``keys`` = sha1 of model name + embedded text, ``vectors`` float16)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {str(k): v.astype(np.float32) for k, v in zip(z["keys"], z["vectors"])}
    except (OSError, KeyError, ValueError):
        return {}


def save_vectors(path: Path, vectors: dict[str, np.ndarray]) -> None:
    """Write a vector cache atomically."""
    keys = sorted(vectors)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, keys=np.array(keys), vectors=np.stack([vectors[k] for k in keys]).astype(np.float16))
    tmp.replace(path)


def write_shipped_vectors(passages: list[Passage] | None = None, path: Path = SHIPPED_VECTORS) -> int:
    """Regenerate ``resources/corpus/vectors.npz`` for the installed UP (maintainers, after a UP upgrade)."""
    from tapas_mcp.memory.embeddings import MiniLMEmbeddingFunction  # lazy: as in _vkey

    passages = passages if passages is not None else corpus()
    texts = [embed_text(p) for p in passages]
    vecs = MiniLMEmbeddingFunction().encode(texts)
    save_vectors(path, {_vkey(t): v for t, v in zip(texts, vecs)})
    return len(texts)


def _rag_path(settings: Settings | None, path: str | Path | None) -> Path:
    if path is not None:
        return Path(path)
    if settings is None:
        raise ConfigError("the documentation index needs the settings (its home) or a path")
    return Path(settings.home) / "rag"


def build_index(
    progress_cb: ProgressCallback | None = None,
    *,
    settings: Settings | None = None,
    path: str | Path | None = None,
    force: bool = False,
    passages: list[Passage] | None = None,
    services: Any = None,
) -> Retriever:
    """Open the index, (re)building it when missing, stale (corpus fingerprint) or ``force``.

    ``progress_cb(fraction, message)`` is called while passages are embedded. Returns the
    :class:`Retriever` (the caller keeps it: the runtime holds one). Old collections (other
    fingerprints) are deleted. ``services``: the owner's
    :class:`~tapas_mcp.memory.chroma.ChromaServices` (client and embedding function); without it
    the retriever opens its own and closes them in :meth:`Retriever.close`.
    """
    def report(frac: float, msg: str) -> None:
        if progress_cb is not None:
            try:
                progress_cb(frac, msg)
            except Exception:  # a progress sink must not break indexing
                log.debug("progress callback failed", exc_info=True)

    root = _rag_path(settings, path)
    passages = passages if passages is not None else corpus()
    fp = corpus_fingerprint(passages)
    owned = None
    if services is None:
        services = owned = ChromaServices()
    try:
        return _open_index(root, passages, fp, services, owned, force, report, settings)
    except BaseException:
        if owned is not None:
            owned.close()
        raise


def _open_index(root: Path, passages: list[Passage], fp: str, services: Any, owned: Any, force: bool,
                report: Callable[[float, str], None], settings: Settings | None) -> Retriever:
    client = services.client(path=root)
    name = COLLECTION_PREFIX + fp
    existing = {c if isinstance(c, str) else c.name for c in client.list_collections()}
    for old in existing:
        if old.startswith(COLLECTION_PREFIX) and (old != name or force):
            client.delete_collection(old)
    ef = services.embedding_function(settings)
    coll = client.get_or_create_collection(
        name=name, embedding_function=ef, metadata={"hnsw:space": "cosine", "up_version": up_version(), "fingerprint": fp}
    )
    have = coll.count()
    if have != len(passages):
        if have:
            client.delete_collection(name)
            coll = client.get_or_create_collection(
                name=name, embedding_function=ef, metadata={"hnsw:space": "cosine", "up_version": up_version(), "fingerprint": fp}
            )
        t0 = time.perf_counter()
        root.mkdir(parents=True, exist_ok=True)
        cache = load_vectors(SHIPPED_VECTORS)
        cache.update(load_vectors(root / VECTORS_FILE))
        keys = [_vkey(embed_text(p)) for p in passages]
        todo = sum(k not in cache for k in keys)
        report(0.0, f"indexing {len(passages)} UP documentation passages (UP {up_version()}; {todo} to embed)")
        used: dict[str, np.ndarray] = {}
        for start in range(0, len(passages), BATCH):
            chunk = passages[start : start + BATCH]
            ckeys = keys[start : start + BATCH]
            missing = [i for i, k in enumerate(ckeys) if k not in cache]
            if missing:
                fresh = ef.encode([embed_text(chunk[i]) for i in missing])
                for i, v in zip(missing, fresh):
                    cache[ckeys[i]] = v
            vecs = np.stack([cache[k] for k in ckeys])
            used.update(zip(ckeys, vecs))
            coll.add(
                ids=[p.id for p in chunk],
                documents=[p.text for p in chunk],
                metadatas=[{"source": p.source, "title": p.title} for p in chunk],
                embeddings=vecs,
            )
            done = min(len(passages), start + BATCH)
            report(done / len(passages), f"indexed {done}/{len(passages)} passages")
        if todo:
            try:
                save_vectors(root / VECTORS_FILE, used)
            except OSError:
                log.debug("vector cache not written", exc_info=True)
        log.info("RAG index built: %d passages (%d embedded) in %.1f s", len(passages), todo, time.perf_counter() - t0)
    else:
        report(1.0, f"index up to date ({have} passages)")
    return Retriever(passages, coll, fp, ef, owned)


def main(argv: list[str], settings: Settings) -> int:
    """``tapas-mcp index [--force]``: build the index under the settings' home, progress on stderr."""
    t0 = time.perf_counter()
    r = build_index(lambda f, m: print(f"[{f * 100:5.1f}%] {m}", file=sys.stderr), settings=settings,
                    force="--force" in argv)
    r.close()
    print(f"RAG index: {len(r)} passages, fingerprint {r.fingerprint}, {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0

