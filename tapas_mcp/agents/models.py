"""Data models of the agent layer (questions to the user, adaptations, critic verdicts, outcomes)."""

from __future__ import annotations

from typing import Any, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field, field_validator

from tapas_mcp.agents.turns import Transcript
from tapas_mcp.errors import TapasError
from tapas_mcp.results import CodeIssue, ModelBuild, Stage

__all__ = [
    "ModelWorkspace",
    "Commit",
    "Question",
    "CriticVerdict",
    "AdaptationRecord",
    "StageOutcome",
    "Conversation",
    "PendingInput",
    "NeedsInput",
    "AgentFailure",
    "ADAPTATION_REQUESTS",
    "FluentRequest",
    "ActionRequest",
    "ObjectsRequest",
    "AskUser",
    "RejectRequest",
    "RecordAssumption",
    "Assumption",
    "MemoryVerdict",
]

class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Commit(_M):
    """What :meth:`ModelWorkspace.commit` did."""

    accepted: bool
    version: int | None = None
    unchanged: bool = False
    diff: str | None = None
    issues: list[CodeIssue] = Field(default_factory=list)
    note: str | None = Field(default=None, description="why it was not accepted / what to do next")
    broken_downstream: Stage | None = Field(default=None, description="a later stage that no longer builds")


class ModelWorkspace(Protocol):
    """What the agents need from a workspace (the ops layer implements it)."""

    id: str

    def code(self, stage: Stage) -> str | None: ...

    def version(self, stage: Stage) -> int | None: ...

    def versions(self) -> dict[str, int]: ...

    async def check(self, stage: Stage, code: str) -> ModelBuild:
        """Build the current upstream stages plus ``code`` (nothing is written)."""

    async def commit(self, stage: Stage, code: str, *, author: str, reason: str) -> Commit:
        """Check again and commit as a new version built against the current upstream versions."""

    async def recall(self, task: str, agent: str, judge: Any = None) -> tuple[list["MemoryVerdict"], str]:
        """Procedural memories for ``task`` (the whole task: every part's description and what the
        model names), candidates above a low threshold judged by ``judge`` (an LLM backend):
        (a verdict per recalled memory, the instruction block of the applied ones for the prompt)."""

    async def simulate(self, plan: list[Any]) -> Any:
        """What ``plan`` (PlanSteps) does in the current model (sandboxed): an
        :class:`tapas_mcp.agents.intent.Simulation` (facts initially and at the end, each step's changes)."""


# ------------------------------------------------------------------------------ the agents' tools
# One pydantic model per tool: the LLM tool schema and the MCP tools that mirror the requests
# (tapas_mcp.server.tools_agents) are derived from these.

_NAME = {"min_length": 1, "max_length": 200}
_TEXT = {"min_length": 1, "max_length": 4000}


class FluentRequest(_M):
    """Request the addition or modification of a fluent in the domain (the Domain Generator
    applies it or rejects it with a reason). Use it instead of assuming."""

    fluent_name: str = Field(description="e.g. 'color'", **_NAME)
    fluent_description: str = Field(description="what it means, why it is needed", **_TEXT)


class ActionRequest(_M):
    """Request a modification of an existing domain action (preconditions, effects, parameters)."""

    action_name: str = Field(description="e.g. 'stack'", **_NAME)
    change_description: str = Field(description="the change and why", **_TEXT)


class ObjectsRequest(_M):
    """Request the addition of objects the goal needs to the initial state."""

    object_type: str = Field(description="a type of the domain", **_NAME)
    object_description: str = Field(description="the objects and their facts", **_TEXT)


_QTYPES = ("string", "number", "integer", "boolean")


class _AskedQuestion(_M):
    model_config = ConfigDict(extra="ignore", coerce_numbers_to_str=True)
    id: str = Field(default="", description="answer key, a Python identifier")
    question: str = ""
    type: Literal["string", "number", "integer", "boolean"] = "string"

    @field_validator("type", mode="before")
    @classmethod
    def _known_type(cls, v: Any) -> Any:  # an unknown type is asked as text
        return v if v in _QTYPES else "string"


class AskUser(_M):
    """Ask the user for facts the description does not give (never assume them)."""

    model_config = ConfigDict(extra="ignore", coerce_numbers_to_str=True)
    questions: list[_AskedQuestion] = Field(min_length=1)
    why: str = ""

    @field_validator("questions", mode="before")
    @classmethod
    def _listed(cls, v: Any) -> Any:  # one question as an object; entries that are not objects dropped
        v = [v] if isinstance(v, dict) else v
        return [q for q in v if isinstance(q, dict)] if isinstance(v, list) else v


class RecordAssumption(_M):
    """Record a fact you assumed instead of asking (the user sees every assumption and can
    correct it): what you assumed, for which objects, in which part."""

    model_config = ConfigDict(extra="ignore")
    what: str = Field(description="the assumed fact, e.g. 'robot1 starts red'", **_TEXT)
    objects: list[str] = Field(default_factory=list, description="the objects it concerns (empty: all)")
    part: Stage | None = Field(default=None, description="domain, initial_state or goal (default: yours)")


class Assumption(_M):
    """A fact the formulation assumes that the description does not state."""

    what: str
    objects: list[str] = Field(default_factory=list, description="the objects it concerns (empty: all of its kind)")
    part: Stage
    agent: str = ""
    kind: Literal["closed_world", "lowest_value", "chosen"] = Field(
        default="chosen", description="closed_world: unstated Boolean facts are false; lowest_value: an unstated "
                                      "counter/level starts at its default; chosen: the agent chose a value")


class MemoryVerdict(_M):
    """A procedural memory recalled for the task, and whether the agent applies it."""

    summary: str
    score: float
    applied: bool
    reason: str = ""


class RejectRequest(_M):
    """Reject the change request (a false positive): nothing changes; give the reason."""

    reason: str = Field(default="no reason given")


#: adaptation tool -> (its argument model, the stage it changes)
ADAPTATION_REQUESTS: dict[str, tuple[type[_M], Stage]] = {
    "missing_or_incorrect_fluent": (FluentRequest, Stage.DOMAIN),
    "action_modification": (ActionRequest, Stage.DOMAIN),
    "missing_objects": (ObjectsRequest, Stage.INITIAL_STATE),
}


class Question(_M):
    """A question the Initial State Generator asks the user instead of assuming a fact."""

    id: str = Field(description="answer key, e.g. 'colour_b1'", pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
    question: str
    type: Literal["string", "number", "integer", "boolean"] = "string"


class CriticVerdict(_M):
    score: float = Field(ge=0.0, le=1.0, description="σ in [0, 1]")
    feedback: str = ""
    parsed: bool = Field(default=True, description="false: the critic's reply was not valid JSON (scored 0)")


class AdaptationRecord(_M):
    """One tool-mediated request from a downstream agent (or the client) to an upstream agent."""

    tool: Literal["missing_or_incorrect_fluent", "action_modification", "missing_objects"]
    requester: str = Field(description="goal_generator, initial_state_generator or client")
    target: Stage
    arguments: dict[str, str] = Field(default_factory=dict)
    decision: Literal["applied", "rejected", "failed", "refused_recursion_limit"]
    reason: str = ""
    version: int | None = Field(default=None, description="the target stage's version after the request")
    diff: str | None = None


class StageOutcome(_M):
    """What one generator did in this call."""

    stage: Stage
    agent: str
    status: Literal["accepted", "accepted_below_threshold", "invalid", "rejected", "unchanged"]
    version: int | None = None
    diff: str | None = None
    critic_scores: list[float] = Field(default_factory=list)
    critic_feedback: str | None = None
    iterations: int = 0
    fix_rounds: int = Field(default=0, description="validation failures fed back to the agent")
    issues: list[CodeIssue] = Field(default_factory=list)
    note: str | None = None
    memories: list[str] = Field(default_factory=list,
                                description="procedural memories retrieved for this task and given to the agent")
    memory_verdicts: list[MemoryVerdict] = Field(default_factory=list,
                                                 description="every memory recalled, applied or declined, with a reason")
    assumptions: list[Assumption] = Field(default_factory=list, description="what this part assumes")


class Conversation(Transcript):
    """One generation in progress: its transcript (messages without the system prompt, which is
    rebuilt; the pending tool calls; the tool turns) and its loop counters, so that it can be
    suspended and continued in a later call."""

    model_config = ConfigDict(extra="forbid")
    run: int = Field(description="the generation's number within the step (replay order)")
    agent: str
    stage: Stage
    adapting: bool = False
    reason: str = ""
    task: str = ""
    iteration: int = 1
    fixes: int = 0
    fix_rounds: int = 0
    scores: list[float] = Field(default_factory=list)
    best: tuple[float, str, str] | None = Field(default=None, description="(σ, code, feedback) of the best valid answer")
    memories: list[str] = Field(default_factory=list, description="procedural memories given to the agent")
    memory_verdicts: list[MemoryVerdict] = Field(default_factory=list)
    assumptions: list[Assumption] = Field(default_factory=list, description="recorded through record_assumption")


class PendingInput(_M):
    """Questions waiting for the user and the suspended work: the top-level steps of the call, the
    generations that completed in the interrupted step (replayed, not re-run) and the stack of
    conversations waiting for the answer (outermost first)."""

    token: str = Field(description="names this suspension (MRTR request state / resume)")
    agent: str
    stage: Stage
    questions: list[Question]
    origin: str = Field(default="", description="the tool call that was interrupted")
    steps: list[dict[str, Any]] = Field(default_factory=list, description="the call's steps, from the interrupted one")
    requests: int = Field(default=0, description="agent-to-agent requests made before the interrupted step")
    journal: dict[str, dict[str, Any]] = Field(default_factory=dict, description="run -> result of completed generations")
    frames: list[Conversation] = Field(default_factory=list)
    versions: dict[str, int] = Field(default_factory=dict, description="the model's versions when it was suspended")


class NeedsInput(TapasError):
    """Raised through the agent chain when the user must answer questions and cannot be asked now;
    every generation it unwinds adds its conversation to ``frames`` (outermost first)."""

    code = "needs_input"

    def __init__(self, agent: str, stage: Stage, questions: list[Question], why: str = "") -> None:
        super().__init__(
            f"{agent} needs {len(questions)} fact(s) from the user" + (f": {why}" if why else ""),
            hint="call again with `answers` ({question id: value})",
            details={"questions": [q.model_dump() for q in questions]},
        )
        self.agent = agent
        self.stage = stage
        self.questions = questions
        self.frames: list[Conversation] = []


class AgentFailure(TapasError):
    """An agent could not produce valid code within its limits."""

    code = "agent_failed"
