"""One agent session: the LLM access, limits, progress, questions to the user, the agent-to-agent
request channel (tool-mediated adaptation) and the replay of suspended work, for one tool call on
one workspace.

The session knows the workspace only through :class:`~tapas_mcp.agents.models.ModelWorkspace`
and the generator classes it is given (``agents``), so nothing here imports the ops layer or the
generators module.

Short-term context memory (``AgentMemory``) lives in the workspace's JSON state under the key
``"agents"``: the NL description of each stage, the facts the user answered, the pending
questions with the suspended conversations, and a capped list of recent events.

Resuming (``begin_step(pending)``): the interrupted top-level step is executed again; every
generation (``Generator._run``) is numbered in execution order, and a generation that completed
before the suspension returns its recorded result without an LLM call, while a suspended one
continues its own conversation (the answer becomes the result of its pending tool call).
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable, Mapping
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.models import (
    ADAPTATION_REQUESTS,
    AdaptationRecord,
    Conversation,
    ModelWorkspace,
    PendingInput,
    Question,
    StageOutcome,
)
from tapas_mcp.agents.prompts import render
from tapas_mcp.agents.turns import AgentLLM
from tapas_mcp.config import AgentSettings
from tapas_mcp.llm import LLMBackend
from tapas_mcp.results import Stage

__all__ = ["AgentSession", "AgentMemory", "STATE_KEY", "MAX_EVENTS", "MAX_ANSWERS", "ProgressFn", "ElicitFn", "BackendFor"]

log = logging.getLogger(__name__)

STATE_KEY = "agents"
MAX_EVENTS = 30
#: answers shown in a prompt (the latest), and the characters of a question or an answer shown
MAX_ANSWERS = 40
MAX_ANSWER_CHARS = 300
#: the length of a change request's description (the request models' limit)
MAX_REQUEST_CHARS = 4000

ProgressFn = Callable[[str], Awaitable[None]]
#: ask the user: (message, questions) -> {id: value}, or None when the client cannot / would not answer now
ElicitFn = Callable[[str, list[Question]], Awaitable["dict[str, Any] | None"]]
BackendFor = Callable[[str], LLMBackend]


class AgentMemory(BaseModel):
    """The per-workspace short-term context M_context (kept in workspace state)."""

    model_config = ConfigDict(extra="ignore")
    descriptions: dict[str, str] = Field(default_factory=dict)
    facts: dict[str, Any] = Field(default_factory=dict, description="answers the user gave: {question id: value}")
    questions: dict[str, str] = Field(default_factory=dict, description="question id -> question text")
    events: list[str] = Field(default_factory=list)
    pending: PendingInput | None = None

    def event(self, text: str) -> None:
        self.events.append(text[:300])
        del self.events[:-MAX_EVENTS]

    def facts_text(self, limit: int = MAX_ANSWERS) -> str:
        """The questions asked and the answers the user gave, one line each, the latest ``limit`` (each
        cut to :data:`MAX_ANSWER_CHARS`; "" when none): the generators' facts, and what the critic and
        the intent checker see of the conversation with the user."""

        def cut(text: str) -> str:
            return text if len(text) <= MAX_ANSWER_CHARS else text[:MAX_ANSWER_CHARS - 3] + "..."

        items = list(self.facts.items())
        lines = [f"- {cut(str(self.questions.get(k, k)))} -> {cut(repr(v))}  (answer id `{k}`)"
                 for k, v in items[-limit:]]
        if len(items) > limit:
            lines.insert(0, f"- ({len(items) - limit} earlier answer(s) not shown)")
        return "\n".join(lines)

    def rebase(self, base: "AgentMemory", theirs: "AgentMemory") -> "AgentMemory":
        """This call's changes since ``base`` applied on top of ``theirs`` (a concurrent writer's)."""
        merged = theirs.model_copy(deep=True)
        for name in ("descriptions", "facts", "questions"):
            old = getattr(base, name)
            getattr(merged, name).update({k: v for k, v in getattr(self, name).items()
                                          if k not in old or old[k] != v})
        merged.events += [e for e in self.events if e not in base.events]
        del merged.events[:-MAX_EVENTS]
        if self.pending != base.pending:
            merged.pending = self.pending
        return merged

    def recent_text(self, n: int = 12) -> str:
        """The latest ``n`` events, one line each, latest last ("" when none)."""
        return "\n".join(f"- {e}" for e in self.events[-n:])


class AgentSession:
    """State shared by the agents while serving one call (a chain of generations and requests)."""

    def __init__(
        self,
        workspace: ModelWorkspace,
        backend_for: BackendFor,
        options: AgentSettings | None = None,
        *,
        agents: Mapping[Stage, Callable[["AgentSession"], Any]],
        memory: AgentMemory | None = None,
        progress: ProgressFn | None = None,
        elicit: ElicitFn | None = None,
    ) -> None:
        self.workspace = workspace
        self.backend_for = backend_for
        self.options = options or AgentSettings()
        self.memory = memory or AgentMemory()
        self._progress = progress
        self.elicit = elicit
        self._agents = agents
        self.requests = 0
        self.adaptations: list[AdaptationRecord] = []
        self.outcomes: list[StageOutcome] = []
        self.notes: list[str] = []
        #: what an agent's change request carries while the Goal Generator revises after an intent check
        #: (the flawed steps as simulated); appended to the request's description
        self.findings: str | None = None
        self._generators: dict[Stage, Any] = {}
        # replay of one top-level step (see the module docstring)
        self.journal: dict[str, dict[str, Any]] = {}
        self.step_requests = 0
        self._runs = 0
        self._frames: dict[int, Conversation] = {}
        self._replayed: set[int] = set()

    # ---------------------------------------------------------------- plumbing

    async def progress(self, message: str) -> None:
        log.info("agents[%s]: %s", self.workspace.id, message)
        if self._progress is not None:
            try:
                await self._progress(message)
            except Exception:  # progress must never fail the work
                log.debug("progress callback failed", exc_info=True)

    def note(self, text: str) -> None:
        self.notes.append(text)
        self.memory.event(text)

    def llm(self, agent: str) -> AgentLLM:
        """The LLM of ``agent`` in this session (its calls accounted under its name)."""
        return AgentLLM(self.backend_for(agent), agent, self.workspace.id, self.options.max_tokens)

    def generator(self, stage: Stage | str):
        stage = Stage(stage)
        if stage not in self._generators:
            self._generators[stage] = self._agents[stage](self)
        return self._generators[stage]

    def code(self, stage: Stage | str) -> str | None:
        return self.workspace.code(Stage(stage))

    def version(self, stage: Stage | str) -> int | None:
        return self.workspace.version(Stage(stage))

    # ---------------------------------------------------------------- replay

    def begin_step(self, pending: PendingInput | None = None) -> None:
        """Start a top-level step; with ``pending``, replay its recorded generations and continue its
        suspended conversations."""
        self._runs = 0
        self.journal = dict(pending.journal) if pending else {}
        self._frames = {f.run: f for f in pending.frames} if pending else {}
        if pending is not None:
            self.requests = pending.requests
        self.step_requests = self.requests

    def enter_run(self) -> tuple[int, dict[str, Any] | None, Conversation | None]:
        """Number the next generation: (run, its recorded result or None, its suspended conversation or None)."""
        self._runs += 1
        run = self._runs
        return run, self.journal.get(str(run)), self._frames.pop(run, None)

    def replayed(self, outcome: StageOutcome) -> StageOutcome:
        self._replayed.add(id(outcome))
        return outcome

    def add_outcome(self, outcome: StageOutcome) -> None:
        if id(outcome) not in self._replayed:
            self.outcomes.append(outcome)

    # ---------------------------------------------------------------- the agent chain

    async def run_stage(self, stage: Stage | str, description: str | None, *,
                        instruction: str | None = None) -> StageOutcome:
        """Let the stage's generator (re)write its part; the outcome is appended to ``outcomes``."""
        stage = Stage(stage)
        if description:
            self.memory.descriptions[stage.value] = description
        outcome = await self.generator(stage).generate(self.memory.descriptions.get(stage.value),
                                                       instruction=instruction)
        self.add_outcome(outcome)
        return outcome

    async def request(self, tool: str, requester: str, arguments: Mapping[str, Any]) -> tuple[AdaptationRecord, str]:
        """A downstream agent (or the client) asks the upstream agent for a change.

        Returns the record and the text the requesting LLM receives as the tool result. The target
        agent applies or rejects the request; when applied, the stages between the target and the
        requester are regenerated against the new version (for the client: every later stage that
        exists). Bounded by ``options.recursion_limit`` requests per session. Raises
        ``ValidationError`` for missing arguments. An agent's request made while ``findings`` is set
        (a revision after an intent check) carries them in its description.
        """
        model, target = ADAPTATION_REQUESTS[tool]
        args = {k: str(v) for k, v in model.model_validate(dict(arguments)).model_dump().items()}
        if self.findings and requester != "client":
            key = next(k for k in args if k.endswith("_description"))
            room = MAX_REQUEST_CHARS - len(args[key]) - 1
            if room > 0 and self.findings not in args[key]:
                args[key] += "\n" + self.findings[:room]
        if self.requests >= self.options.recursion_limit:
            rec = AdaptationRecord(tool=tool, requester=requester, target=target.value, arguments=args,
                                   decision="refused_recursion_limit",
                                   reason=f"recursion limit reached ({self.options.recursion_limit} agent-to-agent "
                                          "requests in this call)",
                                   version=self.version(target))
            self.adaptations.append(rec)
            self.note(f"{requester} -> {tool}{args}: refused, recursion limit {self.options.recursion_limit}")
            return rec, render("generator.tools", "refused", REASON=rec.reason, TARGET=target.value)
        self.requests += 1
        await self.progress(f"{requester} requests {tool}({', '.join(f'{k}={v!r}' for k, v in args.items())})"
                            f" from the {target.agent}")
        rec = await self.generator(target).adapt(tool, args, requester)
        self.adaptations.append(rec)
        self.memory.event(f"{requester} -> {tool}{args}: {rec.decision}" + (f" ({rec.reason})" if rec.reason else ""))
        if rec.decision != "applied":
            return rec, render("generator.tools", "not_applied", VERDICT="rejected" if rec.decision == "rejected"
                               else "failed", AGENT=target.agent, REASON=rec.reason or "no reason given",
                               TARGET=target.value, VERSION=rec.version)
        parts = [render("generator.tools", "applied", AGENT=target.agent, TARGET=target.value, VERSION=rec.version)]
        mine = Stage.of_agent(requester)
        between = [s for s in target.downstream if mine is None or s in mine.upstream]
        for later in between:
            if self.code(later) is None:
                continue
            out = await self.run_stage(later, None, instruction=render(
                "generator.feedback", "upstream_changed", UPSTREAM=target.value, TOOL=tool, ARGUMENTS=args))
            parts.append(render("generator.tools", "regenerated", STAGE=later.value, STATUS=out.status,
                                VERSION=out.version))
        for st in (target, *between):
            code = self.code(st)
            if code is not None:
                parts.append(render("generator.tools", "code", STAGE=st.value, CODE=code.strip()))
        return rec, "\n".join(parts)

