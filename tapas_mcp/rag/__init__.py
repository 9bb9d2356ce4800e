"""Retrieval over Unified Planning documentation (paper §IV-A solver-debugger).

* :mod:`~tapas_mcp.rag.corpus` - passages from the installed ``unified_planning`` (docstrings and
  signatures) plus the project cookbook ``resources/corpus/*.md`` (error -> cause -> fix);
* :mod:`~tapas_mcp.rag.index` - :func:`build_index`: chromadb (cosine,
  offline embeddings) + BM25, fused; rebuilt when the corpus fingerprint (UP version) changes.
"""

from tapas_mcp.rag.corpus import Passage, api_passages, cookbook_passages, corpus, corpus_fingerprint, up_version
from tapas_mcp.rag.index import Hit, Retriever, build_index

__all__ = [
    "Passage",
    "api_passages",
    "cookbook_passages",
    "corpus",
    "corpus_fingerprint",
    "up_version",
    "Hit",
    "Retriever",
    "build_index",
]
