"""The results of LLM mode (generate_* with a description, the adaptation tools, plan_task) and
the helpers that shape them. A result whose work is suspended names it with a private resume token
(kept out of the published schema: tools/list stays small; the MCP layer reads it)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, PrivateAttr

from tapas_mcp.agents.intent import IntentCheck
from tapas_mcp.agents.models import ADAPTATION_REQUESTS, AdaptationRecord, Question, StageOutcome
from tapas_mcp.llm import UsageSnapshot
from tapas_mcp.ops.models import AuthoringResult, DebugResult, DomainUpdate, Pointing, _Out
from tapas_mcp.results import SolveResult

__all__ = ["LLMAuthoringResult", "AdaptationResult", "PlanTaskResult", "ADAPTATION_TOOLS", "MAX_DIFF_CHARS",
           "MAX_PLAN_STEPS", "workspace_resources", "trim_outcomes"]

ADAPTATION_TOOLS = tuple(ADAPTATION_REQUESTS)
MAX_DIFF_CHARS = 6000
MAX_PLAN_STEPS = 300
_RESUME = Field(default=None)  # needs_input: names the suspended work (pass it back with `answers`)


class _Resumable(Pointing):
    """A result whose token of the suspended work is kept out of the published schema (tools/list
    stays small); the MCP layer reads it for the MRTR request state."""

    _resume: str | None = PrivateAttr(default=None)

    @property
    def resume(self) -> str | None:
        return self._resume

    def resuming(self, token: str | None) -> "_Resumable":
        self._resume = token
        return self

class LLMAuthoringResult(AuthoringResult):
    """An AuthoringResult of LLM mode: what the agents did, questions for the user, LLM usage."""

    _resume: str | None = PrivateAttr(default=None)
    resume = _Resumable.resume
    resuming = _Resumable.resuming

    mode: Literal["client_code", "llm"] = "llm"
    status: Literal["accepted", "accepted_below_threshold", "unchanged", "needs_input", "invalid", "not_run"] = Field(
        default="accepted",
        description="accepted_below_threshold: the critic's iteration limit was reached, the best valid answer "
                    "was used; needs_input: answer `questions` and call again with `answers`")
    questions: list[Question] = Field(default_factory=list, description="facts the agents need from the user")
    stages: list[StageOutcome] = Field(default_factory=list, description="every generation in this call, in order")
    adaptations: list[AdaptationRecord] = Field(default_factory=list, description="tool-mediated change requests")
    notes: list[str] = Field(default_factory=list)
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot, description="LLM calls and tokens of this call")
    resources: list[str] = Field(default_factory=list, description="URIs with the full code")


class AdaptationResult(_Resumable):
    """Outcome of a change request (missing_or_incorrect_fluent, action_modification, missing_objects)."""

    workspace: str
    tool: str
    target: str
    decision: Literal["applied", "rejected", "failed", "refused_recursion_limit", "needs_input"]
    reason: str = ""
    version: int | None = Field(default=None, description="the target's version after the request")
    diff: str | None = None
    stages: list[StageOutcome] = Field(default_factory=list, description="the change and the regenerated later stages")
    adaptations: list[AdaptationRecord] = Field(default_factory=list)
    questions: list[Question] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    next_step: str | None = None
    shared_domain: DomainUpdate | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)


class PlanTaskResult(Pointing):
    """plan_task: formulated (three stages), solved and validated, or what is missing."""

    # the LLM usage of the plan-intent check (the checker and the goal revisions it caused), for the
    # benchmarks; kept out of the published schema (tools/list stays small)
    _intent_usage: UsageSnapshot | None = PrivateAttr(default=None)

    @property
    def intent_usage(self) -> UsageSnapshot | None:
        return self._intent_usage

    workspace: str | None  # null: nothing was accepted into the workspace this call created, so none was kept
    created_workspace: bool = False
    status: Literal["solved", "unsolvable", "timeout", "unsupported", "error", "needs_input", "invalid"]
    versions: dict[str, int] = Field(default_factory=dict)
    stages: list[StageOutcome] = Field(default_factory=list)
    adaptations: list[AdaptationRecord] = Field(default_factory=list)
    questions: list[Question] = Field(default_factory=list)
    resume: str | None = _RESUME
    solve: SolveResult | None = None
    intent_check: IntentCheck | None = None  # the plan checked against the text (agents.intent)
    debug: DebugResult | None = None  # the solver-debugger's rounds (the model had no plan: unsolvable, timeout)
    plan_truncated: bool = False
    plan_id: int | None = None
    notes: list[str] = Field(default_factory=list)
    next_step: str | None = None
    shared_domain: DomainUpdate | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)
    elapsed_s: float = 0.0




def workspace_resources(ws: str) -> list[str]:
    base = f"tapas://workspaces/{ws}/"
    return [base + n for n in ("domain.py", "initial_state.py", "goal.py", "history", "plan")]


def trim_outcomes(outcomes: list[StageOutcome]) -> list[StageOutcome]:
    """The outcomes with each diff cut to :data:`MAX_DIFF_CHARS` (the history resource has it whole)."""
    out = []
    for o in outcomes:
        if o.diff and len(o.diff) > MAX_DIFF_CHARS:
            o = o.model_copy(update={"diff": o.diff[:MAX_DIFF_CHARS] + "\n... (full diff: the history resource)"})
        out.append(o)
    return out
