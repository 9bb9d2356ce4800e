"""Result models of the operations behind the MCP tools (structured tool output)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr

from tapas_mcp.llm.usage import UsageSnapshot
from tapas_mcp.results import (
    CodeIssue,
    ErrorInfo,
    ModelSummary,
    SandboxReport,
    SolveResult,
    Stage,
    ValidationResult,
)

__all__ = [
    "AuthoringResult",
    "NextCall",
    "Pointing",
    "DebugRound",
    "DebugResult",
    "DownstreamCheck",
    "PDDLLoadResult",
    "SolveOutcome",
    "ValidateOutcome",
    "WorkspaceView",
    "ToolError",
    "PlanCheck",
    "DomainUpdate",
]


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NextCall(BaseModel):
    """The call a result points the client at next, as data: ops says what comes next, the server
    names its tool (``server/next_step.py`` renders it as the result's ``next_step`` text).

    ``call``: ``write`` the stage after ``stage`` is written (or ``solve`` after the goal);
    ``fix_downstream`` the ``stage`` that the new version of ``after`` broke; ``create_first`` the
    missing upstream ``stage``; ``answer`` the questions and generate ``stage`` again; ``answer_adapt``
    the questions of a change request (``agent``: the agent that asks first, None when the change was
    applied) and continue with plan_task or the generation of ``stage``; ``solve`` the workspace;
    ``answer_plan`` the questions and call plan_task again."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    call: Literal["write", "fix_downstream", "create_first", "answer", "answer_adapt", "solve", "answer_plan"]
    stage: Stage | None = None
    after: Stage | None = None
    agent: str | None = None


class Pointing(_Out):
    """A result with a ``next_step`` text for the client: ops sets either the text (no tool named) or
    :class:`NextCall` (``pointing``), which the server renders with the tool's name."""

    _next: NextCall | None = PrivateAttr(default=None)

    @property
    def next(self) -> NextCall | None:
        return self._next

    def pointing(self, nxt: NextCall | None):
        self._next = nxt
        return self


class PlanCheck(_Out):
    """A stored plan of a workspace on a shared domain, checked against a new version of it."""

    workspace: str
    outcome: Literal["valid", "re_solved", "breaks"]
    detail: str = ""


class DomainUpdate(_Out):
    """What a domain change did to the shared domain its workspace started from."""

    name: str
    # proposed: waits for decide_domain_update; conflict: another change on the same base won (version:
    # the winner's); failed: the step could not run (nothing was written to the shared domain)
    outcome: Literal["published", "proposed", "applied", "rejected", "conflict", "off", "failed"]
    version: int | None = None
    base_version: int | None = None
    checked: list[PlanCheck] = Field(default_factory=list)  # the other tasks' plans, re-validated
    review: str = ""  # the critic's review, or why it was skipped
    message: str = ""


class DownstreamCheck(_Out):
    stage: Stage
    ok: bool
    issues: list[CodeIssue] = Field(default_factory=list)


class AuthoringResult(Pointing):
    """Outcome of submitting the code of one stage (domain, initial state or goal)."""

    workspace: str | None = Field(description="workspace id (pass it to the next calls); null: none was created")
    created_workspace: bool = False
    stage: Stage
    mode: Literal["client_code", "llm"] = Field(description="who wrote the code")
    accepted: bool = Field(description="true: the code passed every check and is the stage's new version")
    version: int | None = Field(default=None, description="the stage's current version after this call")
    unchanged: bool = Field(default=False, description="the code equals the current version")
    diff: str | None = Field(default=None, description="unified diff to the previous version")
    issues: list[CodeIssue] = Field(default_factory=list, description="what to fix (when not accepted)")
    summary: ModelSummary | None = None
    downstream: list[DownstreamCheck] = Field(
        default_factory=list, description="later stages re-checked against this version; fix those that fail"
    )
    next_step: str | None = Field(default=None, description="what to call next")  # rendered from `next` by the server
    sandbox: SandboxReport | None = None
    shared_domain: DomainUpdate | None = None
    elapsed_s: float = 0.0


class PDDLLoadResult(_Out):
    workspace: str
    created_workspace: bool = False
    summary: ModelSummary
    domain_version: int
    problem_version: int | None = None
    notes: list[str] = Field(default_factory=list, description="normalisations applied to the PDDL")
    shared_domain: DomainUpdate | None = None
    elapsed_s: float = 0.0


class DebugRound(_Out):
    failure: str = Field(description="what failed before this round")
    stage: str | None = Field(default=None, description="the part the debugger changed")
    passages: list[str] = Field(default_factory=list, description="ids of the retrieved passages (cited first)")
    rationale: str = ""
    diff: str = ""
    accepted: bool = Field(default=False, description="the proposal passed the checks and is the new version")
    version: int | None = None
    issues: list[CodeIssue] = Field(default_factory=list, description="why a proposal was rejected")


class DebugResult(_Out):
    workspace: str
    outcome: Literal["fixed", "already_ok", "not_fixed"]
    rounds: list[DebugRound] = Field(default_factory=list)
    solve: SolveResult | None = Field(default=None, description="the last solve (after the last accepted fix)")
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    elapsed_s: float = 0.0


class SolveOutcome(_Out):
    workspace: str | None  # null: PDDL given without a workspace had no plan, so none was created
    created_workspace: bool = False
    source: Literal["pddl", "code"] = Field(description="model the plan was computed from")
    source_versions: dict[str, int] = Field(default_factory=dict)
    result: SolveResult
    plan_id: int | None = None
    shared_domain: DomainUpdate | None = None
    debug: DebugResult | None = Field(
        default=None, description="the solver-debugger's rounds when it ran after the solve failed (a modelling failure; for plan_task also a timeout)")


class ValidateOutcome(_Out):
    workspace: str | None = None
    result: ValidationResult


class WorkspaceView(_Out):
    workspace: str
    title: str | None = None
    created_at: str
    updated_at: str
    versions: dict[str, int] = Field(default_factory=dict, description="current version of each artifact")
    has_complete_model: bool = Field(description="domain, initial state and goal are all present and build")
    last_plan_status: str | None = None
    resources: list[str] = Field(default_factory=list, description="resource URIs with the full texts")


class ToolError(_Out):
    """Structured error content of a failed tool call (isError=true)."""

    error: ErrorInfo
    workspace: str | None = None
