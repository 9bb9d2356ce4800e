"""One RAG index per test session (built in a temporary directory from the shipped vectors)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def retriever(tmp_path_factory):
    from tapas_mcp.rag.index import build_index

    return build_index(path=tmp_path_factory.mktemp("rag"))
