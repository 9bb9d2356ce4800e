"""Pydantic data models shared by every layer (and returned by MCP tools as structured content).

They are plain data: they cross process boundaries as JSON (``model_dump(mode="json")`` /
``model_validate``), never as pickles.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from pydantic_core import core_schema

__all__ = [
    "ErrorInfo",
    "CodeIssue",
    "Param",
    "TypeInfo",
    "FluentInfo",
    "ActionInfo",
    "ObjectInfo",
    "ModelSummary",
    "SandboxReport",
    "ModelBuild",
    "PlanStep",
    "ValidationResult",
    "SolveStatus",
    "SolveAttempt",
    "SolveResult",
    "CodePart",
    "Stage",
    "STAGES",
]


class Stage(StrEnum):
    """The three parts of a model, in build order (each part's code runs after its upstream parts',
    in one namespace), with the generator agent that writes each. The one list of stages: every
    other ordering of parts derives from this enum.

    On the wire a stage is its plain string (``"initial_state"``); the JSON schema of a ``Stage``
    field is the inline ``{"enum": [...], "type": "string"}`` a ``Literal`` gives, so tool schemas
    stay as they were.
    """

    DOMAIN = "domain"
    INITIAL_STATE = "initial_state"
    GOAL = "goal"

    @property
    def agent(self) -> str:
        """The generator agent that writes this stage (``domain_generator``, ...)."""
        return f"{self.value}_generator"

    @property
    def upstream(self) -> tuple["Stage", ...]:
        """The stages this one is built on (its code runs after theirs), in order."""
        return STAGES[: STAGES.index(self)]

    @property
    def downstream(self) -> tuple["Stage", ...]:
        """The stages built on this one, in order."""
        return STAGES[STAGES.index(self) + 1:]

    @classmethod
    def of_agent(cls, agent: str) -> "Stage | None":
        """The stage ``agent`` writes (``None`` for agents that write no stage)."""
        return next((s for s in cls if s.agent == agent), None)

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: Any) -> core_schema.CoreSchema:
        # validated as the literal strings (the schema a Literal has), then made a Stage
        return core_schema.no_info_after_validator_function(
            cls, core_schema.literal_schema([s.value for s in cls]),
            serialization=core_schema.plain_serializer_function_ser_schema(str, when_used="json"))


#: the stages in build order
STAGES: tuple[Stage, ...] = tuple(Stage)


class _Data(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorInfo(_Data):
    """A structured error: stable ``code``, readable ``message``, optional ``hint`` and details."""

    code: str = Field(description="stable machine-readable error code, e.g. 'not_found', 'code_rejected'")
    message: str = Field(description="what went wrong, written for a person or an LLM")
    hint: str | None = Field(default=None, description="what to do instead")
    details: dict = Field(default_factory=dict)


class CodeIssue(_Data):
    """One problem found in submitted UP code, LLM-readable (where, what, what to use instead)."""

    part: Stage | Literal["combined"] = Field(description="which code part the issue is in")
    kind: Literal["syntax", "forbidden", "runtime", "structure", "limit", "output"] = Field(
        description="syntax error, AST-gate rejection, exception when run, structural check, resource limit, bad result"
    )
    message: str
    line: int | None = Field(default=None, description="1-based line in that part's code")
    col: int | None = None
    source_line: str | None = Field(default=None, description="the offending source line")
    hint: str | None = None
    exception_type: str | None = Field(default=None, description="for runtime issues: the exception class")


class CodePart(_Data):
    stage: Stage
    code: str


class Param(_Data):
    name: str
    type: str


class TypeInfo(_Data):
    name: str
    parent: str | None = None


class FluentInfo(_Data):
    name: str
    type: str = Field(description="'bool', 'int', 'real', 'int[0,100]' or a user type name")
    params: list[Param] = Field(default_factory=list)
    default: str | None = None


class ActionInfo(_Data):
    name: str
    params: list[Param] = Field(default_factory=list)
    preconditions: list[str] = Field(default_factory=list)
    effects: list[str] = Field(default_factory=list)


class ObjectInfo(_Data):
    name: str
    type: str


class ModelSummary(_Data):
    """What a UP problem contains, compact enough for a tool result."""

    name: str | None = None
    types: list[TypeInfo] = Field(default_factory=list)
    fluents: list[FluentInfo] = Field(default_factory=list)
    actions: list[ActionInfo] = Field(default_factory=list)
    objects: list[ObjectInfo] = Field(default_factory=list)
    initial_values: list[str] = Field(
        default_factory=list, description="explicit initial values that differ from the defaults, e.g. 'on(a, b) := true'"
    )
    goals: list[str] = Field(default_factory=list)
    features: list[str] = Field(default_factory=list, description="UP problem-kind features, e.g. NUMERIC_FLUENTS")
    numeric: bool = Field(default=False, description="true when the problem uses numeric fluents")


class SandboxReport(_Data):
    """Which protection layers were active for a sandboxed job."""

    mode: str
    layers: list[str] = Field(default_factory=list, description="active layers, e.g. rlimits, netns, setuid, no_new_privs, landlock, seccomp")
    missing: list[str] = Field(default_factory=list, description="layers unavailable on this machine (only in best_effort mode)")
    zygote: bool = Field(default=False, description="job forked from a warm zygote (vs a fresh process)")


class ModelBuild(_Data):
    """Result of running domain (+ initial state + goal) code in the sandbox."""

    ok: bool
    stage: Stage = Field(description="the last stage included in the build")
    issues: list[CodeIssue] = Field(default_factory=list)
    summary: ModelSummary | None = None
    domain_pddl: str | None = None
    problem_pddl: str | None = None
    stdout: str = Field(default="", description="what the code printed (capped)")
    elapsed_s: float = 0.0
    sandbox: SandboxReport | None = None


class PlanStep(_Data):
    index: int = Field(description="0-based position in the plan")
    action: str
    args: list[str] = Field(default_factory=list)

    def text(self) -> str:
        return f"{self.action}({', '.join(self.args)})"


class ValidationResult(_Data):
    valid: bool | None = Field(description="true: the plan is applicable and reaches the goal; null: not checked")
    validator: str | None = Field(default=None, description="which validator ran")
    reason: str | None = Field(default=None, description="why the plan is invalid")
    failed_step: int | None = Field(default=None, description="0-based index of the first inapplicable step")
    unsatisfied_goals: list[str] = Field(default_factory=list)


#: ``unsolvable`` covers UP's UNSOLVABLE_PROVEN and UNSOLVABLE_INCOMPLETELY, told apart by
#: :attr:`SolveResult.proven` (true only for a proof; false: the planner gave up without a plan)
SolveStatus = Literal["solved", "unsolvable", "timeout", "unsupported", "error"]


class SolveAttempt(_Data):
    """One configuration the solve ran (a portfolio job or a fallback)."""

    planner: str
    time_s: float | None = None
    outcome: str = Field(description="solved, unsolvable, timeout, error, unsupported, or stopped (another won)")


class SolveResult(_Data):
    status: SolveStatus
    # unsolvable and proven (UP's UNSOLVABLE_PROVEN); unsolvable and not proven: the planner's search gave
    # up (UNSOLVABLE_INCOMPLETELY), another planner may still find a plan. No description: tools/list is capped
    proven: bool = False
    planner: str | None = Field(default=None, description="the planner that ran")
    planner_reason: str | None = Field(default=None, description="why this planner was chosen")
    plan: list[PlanStep] = Field(default_factory=list)
    length: int = 0
    cost: float | None = Field(default=None, description="plan cost under the problem's metric (or its length)")
    planner_time_s: float | None = None
    total_time_s: float | None = None
    validation: ValidationResult | None = None
    message: str | None = None
    error: ErrorInfo | None = None
    features: list[str] = Field(default_factory=list, description="problem-kind features that drove the planner choice")
    compiled: str | None = Field(default=None, description="the compilation the planner ran on (bounded-integers: "
                                                           "numeric fluents as levels); the plan is the original's")
    attempts: list[SolveAttempt] = Field(default_factory=list, description="the configurations tried")
    relaxed_reachable: bool | None = Field(default=None, description="no plan: are all goals reachable ignoring "
                                                                     "delete effects (null: not analysed)")
    ground_actions: int | None = Field(default=None, description="no plan: estimated number of ground actions")
