"""The skill library: definitions are data (``skills/<world>.json``), implementations are small callables.

Adding a skill is adding one definition to the world's JSON file and one function decorated with
:func:`skill` (like ravens' primitives). :func:`check_library` verifies that both sides match.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import lru_cache
from typing import Any

from tapas_mcp import _data
from tapas_mcp.world.models import SkillInfo

__all__ = ["SKILLS_DIR", "SkillFailure", "skill", "implementations", "load_definitions", "check_library"]

#: Top-level directory with one JSON file of skill definitions per world.
SKILLS_DIR = _data.skills()

_IMPL: dict[str, dict[str, Callable[..., Any]]] = {}


class SkillFailure(Exception):
    """Raised by a skill implementation: the skill failed with a stable ``code``."""

    def __init__(self, code: str, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.hint = hint


def skill(world: str, name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``fn(world_obj, **args) -> str`` (the observation text) as skill ``name`` of ``world``.

    The function raises :class:`SkillFailure` on failure. It may return ``(observation, moved)``
    where ``moved`` names the objects the skill meant to move (not reported as side effects).
    """

    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        _IMPL.setdefault(world, {})[name] = fn
        return fn

    return deco


def implementations(world: str) -> dict[str, Callable[..., Any]]:
    return dict(_IMPL.get(world, {}))


@lru_cache(maxsize=8)
def _load(world: str) -> tuple[SkillInfo, ...]:
    path = SKILLS_DIR / f"{world}.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    out = []
    for entry in data["skills"]:
        entry = dict(entry)
        entry.setdefault("world", world)
        out.append(SkillInfo.model_validate(entry))
    return tuple(out)


def load_definitions(world: str) -> dict[str, SkillInfo]:
    """Skill definitions of ``world`` by name (file order)."""
    return {s.name: s for s in _load(world)}


def check_library(world: str) -> list[str]:
    """Mismatches between the definitions file and the registered functions (empty when consistent)."""
    defs = set(load_definitions(world))
    impl = set(_IMPL.get(world, {}))
    problems = [f"{world}: skill {n!r} is defined but has no function" for n in sorted(defs - impl)]
    problems += [f"{world}: function for {n!r} has no definition" for n in sorted(impl - defs)]
    return problems
