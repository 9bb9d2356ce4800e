"""chromadb clients for TAPAS: embedded (under ``TAPAS_HOME``) or a Chroma server by URL.

* setting ``chroma_url`` (``TAPAS_CHROMA_URL``, e.g. ``http://127.0.0.1:8000``) selects :class:`chromadb.HttpClient`, so
  several server replicas share one memory; otherwise a :class:`chromadb.PersistentClient` under
  ``<TAPAS_HOME>/chroma``.
* Telemetry is always off, and every collection is opened with our offline embedding function
  (chromadb's default one would try to download a model) and cosine distance.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from tapas_mcp.config import Settings
from tapas_mcp.errors import ConfigError

__all__ = ["chroma_settings", "make_client", "open_collection", "chroma_url"]

os.environ.setdefault("ANONYMIZED_TELEMETRY", "False")

_CLIENTS: dict[str, Any] = {}
_LOCK = threading.Lock()


def chroma_settings():
    """chromadb ``Settings`` with telemetry off (and reset allowed only for tests)."""
    from chromadb.config import Settings as ChromaSettings

    return ChromaSettings(anonymized_telemetry=False, allow_reset=False)


def chroma_url(settings: Settings) -> str | None:
    """The Chroma server URL, setting ``chroma_url`` (None: embedded mode)."""
    value = (settings.chroma.url or "").strip()
    return value or None


def make_client(*, path: str | Path | None = None, url: str | None = None, token: Any = None):
    """A (cached, per path/URL) chromadb client: ``HttpClient`` for ``url`` (``token``: a bearer
    token, str or SecretStr; default the setting ``chroma_token``), else ``PersistentClient(path)``."""
    import chromadb

    if url:
        u = urlparse(url if "://" in url else f"http://{url}")
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ConfigError(f"TAPAS_CHROMA_URL must look like http://host:port, not {url!r}")
        key = f"url:{u.scheme}://{u.hostname}:{u.port}{u.path}"
        with _LOCK:
            if key not in _CLIENTS:
                headers = {}
                value = token.get_secret_value() if hasattr(token, "get_secret_value") else token
                if value:
                    headers["Authorization"] = f"Bearer {value}"
                _CLIENTS[key] = chromadb.HttpClient(
                    host=u.hostname,
                    port=u.port or (443 if u.scheme == "https" else 8000),
                    ssl=u.scheme == "https",
                    headers=headers or None,
                    settings=chroma_settings(),
                )
            return _CLIENTS[key]
    if path is None:
        raise ConfigError("a chromadb path or URL is needed")
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    key = f"path:{p.resolve()}"
    with _LOCK:
        if key not in _CLIENTS:
            _CLIENTS[key] = chromadb.PersistentClient(path=str(p), settings=chroma_settings())
        return _CLIENTS[key]


def open_collection(client, name: str, ef=None, metadata: dict | None = None):
    """Get or create ``name`` with cosine distance and our embedding function (never chromadb's default)."""
    from tapas_mcp.memory.embeddings import get_embedding_function

    ef = ef or get_embedding_function()
    md = {"hnsw:space": "cosine"}
    md.update(metadata or {})
    return client.get_or_create_collection(name=name, embedding_function=ef, metadata=md)
