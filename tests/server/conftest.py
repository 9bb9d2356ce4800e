"""Fixtures for talking to the real MCP server in-process (mcp.Client) with its own TAPAS_HOME."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.server import build_server

DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"


@pytest.fixture()
def settings(tmp_path):
    return load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1)


@pytest.fixture()
def server(settings):
    return build_server(settings)


def data(result) -> dict:
    """Structured content of a tool result (falls back to the JSON text)."""
    if result.structured_content is not None:
        return result.structured_content
    return json.loads(result.content[0].text)


@pytest.fixture(scope="session")
def demo_code() -> dict[str, str]:
    return {s: (DEMO / f"{s}.py").read_text() for s in ("domain", "initial_state", "goal")}
