"""The execution records: what one plan step did (:class:`StepRecord`, with its :class:`SkillCall`s),
the step-level failure codes and the grounding paths (which path grounded a step)."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.world.models import SkillResult

__all__ = ["GROUNDED_BY", "STEP_ERROR_CODES", "GroundedBy", "RunSkill", "SkillCall", "StepRecord"]

RunSkill = Callable[[str, dict[str, Any]], Awaitable[SkillResult]]

#: step-level failure codes (besides the skills' own codes from ``world.models.ERROR_CODES``)
STEP_ERROR_CODES: dict[str, str] = {
    "unmappable_step": "no skill (or no arguments) could be found for the instruction",
    "turn_limit": "the executor used its turns for the step without finishing it",
    "step_failed": "the executor gave the step up (its reason is in `reason`)",
    "llm_error": "the executor's LLM failed (the step was then mapped deterministically)",
    "effect_not_observed": "the skills ran but the step's effect is not among the world facts (e.g. not heated)",
}

#: which path grounded a step (``StepRecord.grounded_by``)
GROUNDED_BY: dict[str, str] = {
    "deterministic": "the deterministic mapper grounded the step and its skills did it (no LLM call)",
    "llm": "the mapper could not ground the step unambiguously: the LLM executor (ReAct) did",
    "llm_recovery": "the mapper grounded the step, a skill failed: the LLM executor (ReAct) took over",
    "deterministic_fallback": "the LLM executor failed (an LLM error): the mapper grounded the step",
}
GroundedBy = Literal["deterministic", "llm", "llm_recovery", "deterministic_fallback"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SkillCall(_M):
    """One skill the executor ran, and what the world answered."""

    skill: str
    args: dict[str, Any] = Field(default_factory=dict)
    success: bool
    error: str | None = None
    observation: str = ""
    added: list[str] = Field(default_factory=list)
    removed: list[str] = Field(default_factory=list)
    side_effects: list[str] = Field(default_factory=list, description="objects that moved as a side effect")
    sim_steps: int = 0
    wall_s: float = 0.0

    @classmethod
    def of(cls, res: SkillResult) -> SkillCall:
        return cls(skill=res.skill, args=dict(res.args), success=res.success, error=res.error,
                   observation=res.observation, added=list(res.added), removed=list(res.removed),
                   side_effects=[s.object for s in res.side_effects], sim_steps=res.metrics.sim_steps,
                   wall_s=res.metrics.wall_s)


class StepRecord(_M):
    """The log of one plan step."""

    index: int = Field(description="position in the plan being executed (0-based)")
    plan: int = Field(default=0, description="0 = the original plan, k = the plan of the k-th re-planning")
    attempt: int = Field(default=1, description="validator round (1 = first execution)")
    instruction: str
    step: str = Field(description="the plan step, e.g. stack(red, green)")
    grounded_by: GroundedBy = Field(default="deterministic", description="which path grounded the step (GROUNDED_BY)")
    grounding: str = Field(default="", description="why: the mapper's grounding, or why the LLM was asked")
    llm_calls: int = Field(default=0, description="LLM executor calls for this step")
    thoughts: list[str] = Field(default_factory=list, description="the LLM's reasoning text per turn, or the mapper's choices")
    calls: list[SkillCall] = Field(default_factory=list)
    status: Literal["done", "failed"] = "done"
    summary: str = ""
    error: str | None = Field(default=None, description="a skill error code (not_clear, ...) or a STEP_ERROR_CODES key")
    reason: str | None = None
    turns: int = 0
