"""Helpers of the world tests (the module's WorldManager ``wm`` is in tests/conftest.py)."""

from __future__ import annotations


def run(wm, world: str, steps):
    """Run skills in order; assert every one succeeds; return the last result."""
    res = None
    for skill, args in steps:
        res, _ = wm.execute(world, skill, args)
        assert res.success, (skill, args, res.error, res.observation)
    return res
