"""Fixtures of the world tests: one WorldManager (child processes) for the whole module."""

from __future__ import annotations

import pytest

from tapas_mcp.world import WorldManager


@pytest.fixture(scope="module")
def wm():
    m = WorldManager(timeout_s=60, debug_ops=True)
    yield m
    m.close()


def run(wm, world: str, steps):
    """Run skills in order; assert every one succeeds; return the last result."""
    res = None
    for skill, args in steps:
        res, _ = wm.execute(world, skill, args)
        assert res.success, (skill, args, res.error, res.observation)
    return res
