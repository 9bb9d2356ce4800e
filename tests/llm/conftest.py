"""Fixtures for the LLM-layer tests."""

from __future__ import annotations

import pytest

from llm_fakes import FakeServer


@pytest.fixture()
def server():
    """A fresh fake LLM server on 127.0.0.1 (random port)."""
    s = FakeServer()
    yield s
    s.close()


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch):
    """Backends honour proxy variables; the fake servers are local, so keep proxies out."""
    for name in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(name, raising=False)
