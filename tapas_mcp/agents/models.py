"""Data models of the agent layer (questions to the user, adaptations, critic verdicts, outcomes)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.errors import ConfigError, TapasError
from tapas_mcp.results import CodeIssue, Stage

__all__ = [
    "AgentOptions",
    "Question",
    "CriticVerdict",
    "AdaptationRecord",
    "StageOutcome",
    "NeedsInput",
    "AgentFailure",
    "AGENT_FOR_STAGE",
]

#: the generator agent that writes each stage
AGENT_FOR_STAGE: dict[str, str] = {
    "domain": "domain_generator",
    "initial_state": "initial_state_generator",
    "goal": "goal_generator",
}


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class AgentOptions:
    """Loop limits of the agents.

    ``tau``: critic acceptance threshold (σ ≥ τ accepts); ``max_iterations``: critic rounds per
    generation, after which the latest answer is used (and the result says so);
    ``max_fix_attempts``: validation-feedback rounds per iteration; ``recursion_limit``: total
    agent-to-agent requests (tool-mediated adaptations) in one call; ``max_tool_turns``: LLM turns
    with tool calls per generation.
    """

    tau: float = 0.8
    max_iterations: int = 3
    max_fix_attempts: int = 3
    recursion_limit: int = 10
    max_tool_turns: int = 8
    max_tokens: int | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.tau <= 1.0:
            raise ConfigError(f"tau must be in [0, 1], got {self.tau}", code="llm_config_invalid")
        for name in ("max_iterations", "max_fix_attempts", "max_tool_turns"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1", code="llm_config_invalid")
        if self.recursion_limit < 0:
            raise ConfigError("recursion_limit must be >= 0", code="llm_config_invalid")

    @classmethod
    def from_settings(cls, agent: Any) -> "AgentOptions":
        """From the ``agent`` section of the settings (:class:`tapas_mcp.config.AgentSettings`)."""
        return cls(tau=agent.tau, max_iterations=agent.max_iterations, max_fix_attempts=agent.max_fix_attempts,
                   recursion_limit=agent.recursion_limit, max_tool_turns=agent.max_tool_turns)

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> "AgentOptions":
        """``TAPAS_AGENT_*`` (and ``agent_*`` in the config file) through
        :func:`tapas_mcp.config.load_settings` on ``env`` (default: the process environment)."""
        from tapas_mcp.config import load_settings

        return cls.from_settings(load_settings(env).agent)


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


class NeedsInput(TapasError):
    """Raised through the agent chain when the user must answer questions and cannot be asked now."""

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


class AgentFailure(TapasError):
    """An agent could not produce valid code within its limits."""

    code = "agent_failed"
