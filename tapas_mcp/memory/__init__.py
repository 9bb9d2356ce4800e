"""Procedural memory (paper §III-B) and the offline embedding function shared with :mod:`tapas_mcp.rag`.

* :mod:`~tapas_mcp.memory.embeddings` - :class:`MiniLMEmbeddingFunction` (int8 ONNX all-MiniLM-L6-v2,
  no download, no PyTorch);
* :mod:`~tapas_mcp.memory.chroma` - chromadb clients (embedded under ``TAPAS_HOME`` or a server by
  ``TAPAS_CHROMA_URL``) held by :class:`ChromaServices` (one per runtime), telemetry off, cosine collections;
* :mod:`~tapas_mcp.memory.store` - :class:`MemoryStore` (store / recall / forget / list);
* :mod:`~tapas_mcp.memory.apply` - :func:`apply_memories` (threshold + LLM accept/decline).

The names below are loaded on first use (PEP 562): importing the package (as the MCP server does at
start-up) does not import chromadb or numpy.
"""

import importlib

_SOURCES = {
    "MemoryApplication": "apply", "MemoryDecision": "apply", "apply_memories": "apply",
    "MiniLMEmbeddingFunction": "embeddings", "cosine": "embeddings",
    "ChromaServices": "chroma",
    "DEFAULT_THRESHOLD": "store", "MemoryEntry": "store", "MemoryStore": "store", "ScoredMemory": "store",
}


def __getattr__(name: str):
    module = _SOURCES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


__all__ = [
    "MiniLMEmbeddingFunction",
    "ChromaServices",
    "cosine",
    "MemoryStore",
    "MemoryEntry",
    "ScoredMemory",
    "DEFAULT_THRESHOLD",
    "apply_memories",
    "MemoryApplication",
    "MemoryDecision",
]
