"""Fixtures for the workspace store tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # the package may not be installed in the venv (plain `pytest` run)
    sys.path.insert(0, str(REPO))

from tapas_mcp.config import load_settings  # noqa: E402
from tapas_mcp.workspaces import WorkspaceStore  # noqa: E402


@pytest.fixture()
def store(tapas_home):
    settings = load_settings()
    s = WorkspaceStore(settings.db_path)
    yield s
    s.close()
