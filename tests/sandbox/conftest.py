"""Fixtures for the sandbox tests: one shared pool (strict mode, test-only job kinds enabled)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # plain `pytest` (not `python -m pytest`) does not put the repo on sys.path
    sys.path.insert(0, str(ROOT))

FAKE_KEY = "sk-test-THIS-MUST-NOT-LEAK-1234567890"


@pytest.fixture(scope="session")
def settings():
    from tapas_mcp.config import Settings

    return Settings(sandbox_mode="strict", sandbox_workers=2, sandbox_cpu_s=3, sandbox_wall_s=8, sandbox_memory_mb=1024)


@pytest.fixture(scope="session")
def pool(settings):
    from tapas_mcp.planning.sandbox import SandboxPool

    # a secret in the server's environment must never reach a zygote or a job
    old = os.environ.get("TAPAS_LLM_API_KEY")
    os.environ["TAPAS_LLM_API_KEY"] = FAKE_KEY
    try:
        p = SandboxPool(settings, test_jobs=True)
        p.run("ping", {}, profile="code", timeout_s=30)  # start a zygote while the key is set
    finally:
        if old is None:
            os.environ.pop("TAPAS_LLM_API_KEY", None)
        else:
            os.environ["TAPAS_LLM_API_KEY"] = old
    yield p
    p.close()
