"""Shared fixtures. Every test gets its own TAPAS_HOME so nothing leaks between tests."""

from __future__ import annotations

from pathlib import Path

import random

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = (REPO.parent / "shared" / "benchmarks" / "llmp").resolve()


def pytest_addoption(parser):
    parser.addoption("--test-order", default="file", metavar="file|reverse|SEED",
                     help="run the collected tests in file order, reversed, or shuffled with an integer seed "
                          "(to find tests that pass only after another; pytest-randomly is not in the lock)")


def pytest_collection_modifyitems(config, items):
    order = config.getoption("--test-order")
    if order == "reverse":
        items.reverse()
    elif order != "file":
        random.Random(int(order)).shuffle(items)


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


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    """A TAPAS home for one test module (the module's ``rt`` and any store opened on the same home)."""
    return tmp_path_factory.mktemp("module") / "home"


@pytest.fixture(scope="module")
def rt(home):
    """A real Runtime (workspace store + one sandbox worker) on the module's home, closed afterwards."""
    from tapas_mcp.config import load_settings
    from tapas_mcp.ops.runtime import Runtime

    runtime = Runtime.open(load_settings(env={}, home=str(home), sandbox_workers=1))
    try:
        yield runtime
    finally:
        runtime.close()


@pytest.fixture(scope="module")
def wm():
    """One WorldManager (world child processes) for the module's tests, closed afterwards."""
    from tapas_mcp.world import WorldManager

    m = WorldManager(timeout_s=60, debug_ops=True)
    yield m
    m.close()
