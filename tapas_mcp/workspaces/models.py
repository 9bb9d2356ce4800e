"""Pydantic models returned by :class:`tapas_mcp.workspaces.store.WorkspaceStore`.

All models are plain JSON-able data (``extra="forbid"``) so tools can return them as structured
content unchanged.  Timestamps are UTC ISO-8601 strings with microseconds and a ``+00:00`` offset.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from tapas_mcp.results import STAGES, SolveResult

__all__ = [
    "ArtifactKind",
    "ARTIFACT_KINDS",
    "CODE_KINDS",
    "PDDL_KINDS",
    "WorkspaceSource",
    "PlanOrigin",
    "WorkspaceInfo",
    "ArtifactVersion",
    "BuildRecord",
    "PlanRecord",
    "CallRecord",
    "WorkspaceState",
    "DomainLink",
    "SharedDomainVersion",
    "SharedDomainInfo",
]

ArtifactKind = Literal["domain", "initial_state", "goal", "domain_pddl", "problem_pddl"]
#: UP Python code parts, in execution order.
CODE_KINDS: tuple[str, ...] = tuple(s.value for s in STAGES)
#: PDDL source texts.
PDDL_KINDS: tuple[str, ...] = ("domain_pddl", "problem_pddl")
ARTIFACT_KINDS: tuple[str, ...] = CODE_KINDS + PDDL_KINDS

WorkspaceSource = Literal["code", "pddl"]
PlanOrigin = Literal["code", "pddl"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class WorkspaceInfo(_Model):
    """Metadata of one workspace (one planning task)."""

    id: str = Field(description="workspace id, 'ws-' + 16 lowercase base32 characters")
    title: str | None = None
    created_at: str
    updated_at: str = Field(description="last artifact commit, build, plan or state change")
    source: WorkspaceSource | None = Field(
        default=None, description="where the model comes from: UP 'code' or 'pddl' (set by the first commit unless given)"
    )
    versions: dict[str, int] = Field(default_factory=dict, description="current version of each committed artifact kind")
    state_version: int = Field(default=0, description="version of the workspace's JSON state (0: never set)")


class ArtifactVersion(_Model):
    """One committed version of an artifact (UP code part or PDDL text)."""

    workspace_id: str
    kind: ArtifactKind
    version: int = Field(description="1, 2, ... per (workspace, kind), without gaps")
    text: str | None = Field(default=None, description="full text (omitted in history listings unless asked for)")
    sha256: str = Field(description="hex SHA-256 of the UTF-8 text")
    size: int = Field(description="UTF-8 size of the text in bytes")
    author: str = Field(description="who committed it, e.g. 'client', 'domain_generator', 'debugger'")
    reason: str = Field(default="", description="why it was committed")
    created_at: str
    diff: str | None = Field(default=None, description="unified diff from the previous version (None for version 1)")
    unchanged: bool = Field(
        default=False, description="true when the commit was identical to the current version and nothing was written"
    )


class BuildRecord(_Model):
    """A recorded model build (a ModelBuild-like JSON dict) with the artifact versions it was built from."""

    id: int
    workspace_id: str
    created_at: str
    ok: bool | None = Field(default=None, description="the build's 'ok' field, if it had one")
    build: dict[str, Any]
    sources: dict[str, int] = Field(default_factory=dict, description="{artifact kind: version} used")


class PlanRecord(_Model):
    """A recorded solve result, read back as the :class:`~tapas_mcp.results.SolveResult` the solve
    path stored (rows written before it was typed read too: see :meth:`_typed_result`)."""

    id: int
    workspace_id: str
    created_at: str
    origin: PlanOrigin = Field(description="whether the plan was computed from the 'pddl' texts or the UP 'code'")
    status: str | None = Field(default=None, description="the result's 'status' field, if it had one")
    result: SolveResult
    sources: dict[str, int] = Field(default_factory=dict, description="{artifact kind: version} used")

    @field_validator("result", mode="before")
    @classmethod
    def _typed_result(cls, value: Any) -> Any:
        """An old row's JSON: its keys that SolveResult knows (fields since removed are dropped; a
        row without a valid status reads as ``error`` and says so in ``message``)."""
        if not isinstance(value, dict):
            return value
        try:
            return SolveResult.model_validate(value)
        except ValidationError:
            pass
        known = {k: v for k, v in value.items() if k in SolveResult.model_fields}
        try:
            return SolveResult.model_validate(known)
        except ValidationError:
            status = known.get("status")
            return SolveResult(status="error", message=f"an old plan record that does not read as a solve result "
                                                       f"(status {status!r})")


class CallRecord(_Model):
    """One logged tool call."""

    id: int
    workspace_id: str | None = None
    created_at: str
    tool: str
    args: dict[str, Any] = Field(default_factory=dict, description="truncated summary of the arguments")
    outcome: str = Field(description="'ok' or an error code")
    elapsed_s: float


class WorkspaceState(_Model):
    """The small free-form JSON state later layers keep per workspace (e.g. pending questions)."""

    workspace_id: str
    state: dict[str, Any] = Field(default_factory=dict)
    version: int = Field(description="0 before the first set, then 1, 2, ...")
    updated_at: str | None = None


DomainStatus = Literal["accepted", "proposed", "rejected"]


class DomainLink(_Model):
    """The shared domain a workspace started from, and the version it is on now."""

    name: str
    started_version: int = Field(description="the version the workspace was created from")
    version: int = Field(description="the version its domain is on now (moves when its own change is accepted)")


class SharedDomainVersion(_Model):
    """One version of a shared domain (see :mod:`tapas_mcp.workspaces.domains`)."""

    name: str
    version: int = Field(description="1, 2, ... per name, without gaps (proposed and rejected ones count)")
    kind: Literal["domain", "domain_pddl"] = Field(description="UP domain code or PDDL")
    text: str | None = Field(default=None, description="the domain (omitted in listings unless asked for)")
    sha256: str
    size: int
    description: str = Field(default="", description="the natural-language description of the domain, if known")
    origin_workspace: str | None = Field(default=None, description="the workspace the version comes from")
    origin_version: int | None = Field(default=None, description="that workspace's domain version")
    author: str
    reason: str = ""
    base_version: int | None = Field(default=None, description="the version it was made from (None for version 1)")
    diff: str | None = Field(default=None, description="unified diff from the base version")
    status: DomainStatus
    status_reason: str = ""
    checks: dict[str, Any] = Field(default_factory=dict, description="what the checks found (re-validated plans, review)")
    created_at: str
    decided_at: str | None = None


class SharedDomainInfo(_Model):
    """A shared-domain name: its head (newest accepted version) and counts."""

    name: str
    kind: Literal["domain", "domain_pddl"]
    head: int | None = Field(default=None, description="the newest accepted version")
    versions: int
    proposed: int = 0
    rejected: int = 0
    workspaces: int = Field(default=0, description="workspaces started from it")
    updated_at: str
