"""The skill worlds behind the tools ``execute_skill``, ``get_world_state``, ``reset_world`` and
``list_skills``: plain functions over a :class:`~tapas_mcp.world.manager.WorldManager` (the
runtime's ``worlds``; its world processes start on first use). Each returns its result model and
the PNG of the world camera when ``image`` was asked (else None). A skill that fails in the world is
a normal ``SkillResult`` (``success: false`` with an error code); a world that cannot answer (crash,
timeout, unknown world or scenario, bad arguments) raises a ``WorldError``.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from tapas_mcp.ops.models import _Out
from tapas_mcp.world.manager import WorldManager
from tapas_mcp.world.models import ERROR_CODES, SkillInfo, SkillResult, WorldState

__all__ = ["SkillLibrary", "SkillArgValue", "SkillResult", "WorldState", "WorldManager",
           "execute_skill", "get_world_state", "reset_world", "list_skills"]

#: a skill argument: an object name or a number (e.g. wait's seconds)
SkillArgValue = str | int | float | bool


class SkillLibrary(_Out):
    """The skills of one world (definitions from ``skills/<world>.json``) and its scenarios."""

    world: str
    scenarios: list[str]
    skills: list[SkillInfo]
    error_codes: dict[str, str] = Field(description="what each error code of a skill result means")


def execute_skill(worlds: WorldManager, world: str, skill: str,
                  args: dict[str, SkillArgValue] | list[SkillArgValue] | None = None, *,
                  image: bool = False) -> tuple[SkillResult, bytes | None]:
    """Run one skill in ``world`` (arguments by name or in order)."""
    return worlds.execute(world, skill, args, image=image)


def get_world_state(worlds: WorldManager, world: str, *, image: bool = False) -> tuple[WorldState, bytes | None]:
    """The world's facts, objects and sim steps since the last reset."""
    return worlds.state(world, image=image)


def reset_world(worlds: WorldManager, world: str, scenario: str | None = None, seed: int = 0, *,
                blocks: list[dict[str, Any]] | None = None, image: bool = False) -> tuple[WorldState, bytes | None]:
    """Rebuild ``world`` in ``scenario`` with ``seed`` (``blocks``: the custom scenario's blocks)."""
    return worlds.reset(world, scenario, seed, options={"blocks": blocks} if blocks else None, image=image)


def list_skills(worlds: WorldManager, world: str) -> tuple[SkillLibrary, None]:
    """The skill definitions and scenarios of ``world`` with the meaning of every error code."""
    skills, scenarios = worlds.list_skills(world)
    return SkillLibrary(world=world, scenarios=scenarios, skills=skills, error_codes=ERROR_CODES), None
