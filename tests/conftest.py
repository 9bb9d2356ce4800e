"""Shared fixtures. Every test gets its own TAPAS_HOME so nothing leaks between tests."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = (REPO.parent / "shared" / "benchmarks" / "llmp").resolve()


@pytest.fixture()
def tapas_home(tmp_path, monkeypatch) -> Path:
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("TAPAS_HOME", str(home))
    return home


@pytest.fixture(scope="session")
def llmp_dir() -> Path:
    if not BENCH.is_dir():
        pytest.skip(f"benchmark data not found at {BENCH}")
    return BENCH
