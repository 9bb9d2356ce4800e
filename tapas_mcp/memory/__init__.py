"""Procedural memory (paper §III-B) and the offline embedding function shared with :mod:`tapas_mcp.rag`.

* :mod:`~tapas_mcp.memory.embeddings` - :class:`MiniLMEmbeddingFunction` (int8 ONNX all-MiniLM-L6-v2,
  no download, no PyTorch);
* :mod:`~tapas_mcp.memory.chroma` - chromadb clients (embedded under ``TAPAS_HOME`` or a server by
  ``TAPAS_CHROMA_URL``), telemetry off, cosine collections;
* :mod:`~tapas_mcp.memory.store` - :class:`MemoryStore` (store / recall / forget / list);
* :mod:`~tapas_mcp.memory.apply` - :func:`apply_memories` (threshold + LLM accept/decline).
"""

from tapas_mcp.memory.apply import MemoryApplication, MemoryDecision, apply_memories
from tapas_mcp.memory.embeddings import MiniLMEmbeddingFunction, cosine, get_embedding_function
from tapas_mcp.memory.store import DEFAULT_THRESHOLD, MemoryEntry, MemoryStore, ScoredMemory, memory_threshold

__all__ = [
    "MiniLMEmbeddingFunction",
    "get_embedding_function",
    "cosine",
    "MemoryStore",
    "MemoryEntry",
    "ScoredMemory",
    "memory_threshold",
    "DEFAULT_THRESHOLD",
    "apply_memories",
    "MemoryApplication",
    "MemoryDecision",
]
