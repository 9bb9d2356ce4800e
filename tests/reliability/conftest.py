"""Fixtures for the hostile-input tests: a strict sandbox pool started while fake secrets sit in
the parent's environment, the traps the payloads aim at (see :class:`tapas_bench.hostile.traps.Traps`),
and an in-process MCP server with its own TAPAS_HOME."""

from __future__ import annotations

import pytest

from tapas_bench.hostile.payloads import payload_settings
from tapas_bench.hostile.traps import Traps, secret_env


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="session")
def hostile_settings(tmp_path_factory):
    return payload_settings(tmp_path_factory.mktemp("hostile") / "home")


@pytest.fixture(scope="session")
def hostile_pool(hostile_settings):
    """SandboxPool(test_jobs=True): the zygote is started with the fake secrets in os.environ."""
    from tapas_mcp.planning.sandbox import SandboxPool

    with secret_env():
        pool = SandboxPool(hostile_settings, test_jobs=True)
        pool.run("ping", {}, profile="code", timeout_s=60)
    yield pool
    pool.close()


@pytest.fixture(scope="session")
def traps(hostile_settings):
    with Traps(db_path=hostile_settings.db_path) as t:
        yield t
