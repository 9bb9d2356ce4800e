"""Pydantic models returned by the skill worlds (they cross the process boundary as JSON)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "ERROR_CODES",
    "SkillParam",
    "SkillInfo",
    "SideEffect",
    "SkillMetrics",
    "SkillResult",
    "ObjectState",
    "WorldState",
]

#: Stable error codes a skill can return (``SkillResult.error``), with their meaning.
ERROR_CODES: dict[str, str] = {
    "bad_args": "missing, unknown or ill-typed arguments, or an impossible combination (e.g. a block on itself)",
    "unknown_object": "an argument names no object of the right kind in this world",
    "unknown_skill": "the world has no skill of that name",
    "not_clear": "something is on top of the block (or on the target)",
    "not_holding": "the hand does not hold the object the skill needs",
    "hand_full": "the hand already holds something",
    "not_on": "the block is not on the object the skill names",
    "unreachable": "the arm cannot reach the pose (IK error too large or out of the workspace)",
    "grasp_failed": "the fingers did not close on the object, or it does not fit the gripper",
    "place_unstable": "after settling the placed object (or the tower under it) did not stay where placed",
    "collision": "the motion would hit / hit another object",
    "not_near": "the agent is not near the object it must act on (walk_to first)",
    "container_closed": "the container's door is closed",
    "already_open": "the door is already open",
    "already_closed": "the door is already closed",
    "blocked": "the door did not reach the commanded angle",
    "not_a_container": "the object has no door / interior",
    "not_switchable": "the object cannot be switched on or off",
    "no_space": "no free spot on the target surface",
}


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SkillParam(_M):
    name: str
    type: str = Field(description="object kind the argument must name (block, support, item, container, ...) or 'number'")
    description: str = ""
    optional: bool = False
    default: str | int | float | bool | None = None


class SkillInfo(_M):
    """One skill definition from ``skills/<world>.json`` (what an executor agent reads)."""

    name: str
    world: str
    description: str = Field(description="natural-language description for the executor")
    parameters: list[SkillParam] = Field(default_factory=list)
    preconditions: list[str] = Field(default_factory=list, description="symbolic, PDDL-like (with ?param variables)")
    effects: list[str] = Field(default_factory=list, description="symbolic, PDDL-like; 'not (...)' deletes")
    alias_of: str | None = Field(default=None, description="the skill this one is a variant of")
    errors: list[str] = Field(default_factory=list, description="error codes the skill can return")


class SideEffect(_M):
    object: str
    moved_m: float = Field(description="how far the object's centre moved during the skill")
    rotated_rad: float = 0.0


class SkillMetrics(_M):
    sim_steps: int = 0
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    ik_calls: int = 0


class SkillResult(_M):
    """The outcome of one skill: success, what was observed, why it failed, facts from geometry."""

    world: str
    skill: str
    args: dict[str, Any] = Field(default_factory=dict)
    success: bool
    observation: str = Field(description="what happened, in words")
    error: str | None = Field(default=None, description="stable error code (see ERROR_CODES) when success is false")
    hint: str | None = None
    facts: list[str] = Field(default_factory=list, description="world facts after the skill, PDDL-like atoms computed from geometry")
    added: list[str] = Field(default_factory=list, description="facts that became true during the skill")
    removed: list[str] = Field(default_factory=list, description="facts that became false during the skill")
    side_effects: list[SideEffect] = Field(default_factory=list, description="other objects that moved")
    metrics: SkillMetrics = Field(default_factory=SkillMetrics)


class ObjectState(_M):
    name: str
    kind: str
    position: list[float]
    yaw: float = 0.0
    tilt_rad: float = 0.0
    size: list[float] = Field(default_factory=list, description="extents x, y, z in metres")
    color: str | None = None
    extra: dict[str, Any] = Field(default_factory=dict)


class WorldState(_M):
    world: str
    scenario: str
    seed: int
    facts: list[str] = Field(default_factory=list)
    objects: list[ObjectState] = Field(default_factory=list)
    sim_steps: int = Field(default=0, description="physics steps since the last reset")
    sim_time_s: float = 0.0
    restarted: bool = Field(default=False, description="the world process was restarted (after a crash) before this call")
