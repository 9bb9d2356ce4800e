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
