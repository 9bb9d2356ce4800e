"""chromadb clients for TAPAS: embedded (under ``TAPAS_HOME``) or a Chroma server by URL.

* setting ``chroma_url`` (``TAPAS_CHROMA_URL``, e.g. ``http://127.0.0.1:8000``) selects :class:`chromadb.HttpClient`, so
  several server replicas share one memory; otherwise a :class:`chromadb.PersistentClient` under
  ``<TAPAS_HOME>/chroma``.
* Telemetry is off through the client's settings (``anonymized_telemetry=False``; chromadb 1.5's
  product telemetry is a no-op besides), and every collection is opened with our offline embedding
  function (chromadb's default one would try to download a model) and cosine distance.
* :class:`ChromaServices` holds the clients and embedding functions of one owner (the
  :class:`~tapas_mcp.ops.runtime.Runtime`, or a standalone store): opened on first use, shared by
  that owner's memory store and documentation index, closed by :meth:`ChromaServices.close`.
  Nothing is cached at module level.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from tapas_mcp.config import Settings
from tapas_mcp.errors import ConfigError

__all__ = ["ChromaServices", "chroma_settings", "open_client", "open_collection", "chroma_url"]


def chroma_settings():
    """chromadb ``Settings`` with telemetry off (and reset not allowed)."""
    from chromadb.config import Settings as ChromaSettings  # lazy: chromadb (~500 ms), on the first client

    return ChromaSettings(anonymized_telemetry=False, allow_reset=False)


def chroma_url(settings: Settings) -> str | None:
    """The Chroma server URL, setting ``chroma_url`` (None: embedded mode)."""
    value = (settings.chroma.url or "").strip()
    return value or None


def _client_key(path: str | Path | None, url: str | None) -> tuple[str, Any]:
    """``("url", parsed URL)`` or ``("path", resolved directory)``; ``ConfigError`` for neither or a bad URL."""
    if url:
        u = urlparse(url if "://" in url else f"http://{url}")
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ConfigError(f"TAPAS_CHROMA_URL must look like http://host:port, not {url!r}")
        return f"url:{u.scheme}://{u.hostname}:{u.port}{u.path}", u
    if path is None:
        raise ConfigError("a chromadb path or URL is needed")
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    return f"path:{p.resolve()}", p


def open_client(*, path: str | Path | None = None, url: str | None = None, token: Any = None):
    """A new chromadb client (the caller closes it): ``HttpClient`` for ``url`` (``token``: a bearer
    token, str or SecretStr), else ``PersistentClient(path)``."""
    return _open(*_client_key(path, url), token)


def _open(key: str, where: Any, token: Any):
    import chromadb  # lazy: as in chroma_settings

    if key.startswith("url:"):
        headers = {}
        value = token.get_secret_value() if hasattr(token, "get_secret_value") else token
        if value:
            headers["Authorization"] = f"Bearer {value}"
        return chromadb.HttpClient(
            host=where.hostname,
            port=where.port or (443 if where.scheme == "https" else 8000),
            ssl=where.scheme == "https",
            headers=headers or None,
            settings=chroma_settings(),
        )
    return chromadb.PersistentClient(path=str(where), settings=chroma_settings())


def open_collection(client, name: str, ef, metadata: dict | None = None):
    """Get or create ``name`` with cosine distance and the embedding function ``ef`` (never chromadb's default)."""
    md = {"hnsw:space": "cosine"}
    md.update(metadata or {})
    return client.get_or_create_collection(name=name, embedding_function=ef, metadata=md)


class ChromaServices:
    """The chromadb clients (one per path or server URL) and embedding functions (one per model
    and tokenizer file) of one owner, opened on first use and closed together by :meth:`close`.

    A :class:`~tapas_mcp.ops.runtime.Runtime` holds one and hands it to its memory store and its
    documentation index, so both share one embedding model load; two runtimes share nothing.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients: dict[str, Any] = {}
        self._efs: dict[tuple[str, str], Any] = {}
        self._closed = False

    def client(self, *, path: str | Path | None = None, url: str | None = None, token: Any = None):
        """The client for ``url`` (a Chroma server) or ``path`` (embedded), opened on first use."""
        key, where = _client_key(path, url)
        with self._lock:
            self._check_open()
            if key not in self._clients:
                self._clients[key] = _open(key, where, token)
            return self._clients[key]

    def embedding_function(self, settings: Settings | None = None):
        """The embedding function for ``settings``' model and tokenizer files (without settings:
        the installed model, the shipped tokenizer), built once; the model loads on first use."""
        # lazy: embeddings loads chromadb and onnxruntime (~700 ms), on the first memory or index use
        from tapas_mcp.memory.embeddings import MiniLMEmbeddingFunction, default_model_path, default_tokenizer_path

        key = (str(default_model_path(settings)), str(default_tokenizer_path(settings)))
        with self._lock:
            self._check_open()
            if key not in self._efs:
                self._efs[key] = MiniLMEmbeddingFunction(*key)
            return self._efs[key]

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ConfigError("the chromadb services are closed (the runtime was shut down)", code="runtime_closed")

    def close(self) -> None:
        """Close every client (idempotent); the embedding functions are dropped."""
        with self._lock:
            self._closed = True
            clients, self._clients = list(self._clients.values()), {}
            self._efs.clear()
        for c in clients:
            close = getattr(c, "close", None)
            if close is not None:
                close()
