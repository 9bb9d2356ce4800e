"""One agent session: the LLM access, limits, progress, questions to the user, and the
agent-to-agent request channel (tool-mediated adaptation) for one tool call on one workspace.

Short-term context memory (``AgentMemory``) lives in the workspace's JSON state under the key
``"agents"``: the NL description of each stage, the facts the user answered, the pending
questions, and a capped list of recent events (requests, decisions, commits).
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.models import (
    AGENT_FOR_STAGE,
    AdaptationRecord,
    AgentOptions,
    Question,
    StageOutcome,
)
from tapas_mcp.llm import LLMBackend, LLMRequest, LLMResponse, Message, ToolSpec
from tapas_mcp.planning import api

__all__ = ["AgentSession", "AgentMemory", "PendingInput", "STATE_KEY", "MAX_EVENTS",
           "ProgressFn", "ElicitFn", "BackendFor"]

log = logging.getLogger(__name__)

STATE_KEY = "agents"
MAX_EVENTS = 30

ProgressFn = Callable[[str], Awaitable[None]]
#: ask the user: (message, questions) -> {id: value}, or None when the client cannot / would not answer
ElicitFn = Callable[[str, list[Question]], Awaitable["dict[str, Any] | None"]]
BackendFor = Callable[[str], LLMBackend]


class PendingInput(BaseModel):
    """Questions waiting for the user, and what to run once they are answered."""

    model_config = ConfigDict(extra="forbid")
    agent: str
    stage: str
    questions: list[Question]
    then: list[str] = Field(default_factory=list, description="stages (and 'solve') to run after the answer")
    origin: str = Field(default="", description="the tool call that was interrupted")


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

    def facts_text(self) -> str:
        if not self.facts:
            return ""
        lines = [f"- {self.questions.get(k, k)} -> {v!r}  (answer id `{k}`)" for k, v in self.facts.items()]
        return "Facts the user gave (use them; do not ask again):\n" + "\n".join(lines)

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
        if not self.events:
            return ""
        return "Recent context (latest last):\n" + "\n".join(f"- {e}" for e in self.events[-n:])


class AgentSession:
    """State shared by the agents while serving one call (a chain of generations and requests)."""

    def __init__(
        self,
        rt,
        workspace: str,
        backend_for: BackendFor,
        options: AgentOptions | None = None,
        *,
        memory: AgentMemory | None = None,
        progress: ProgressFn | None = None,
        elicit: ElicitFn | None = None,
    ) -> None:
        self.rt = rt
        self.workspace = workspace
        self.backend_for = backend_for
        self.options = options or AgentOptions()
        self.memory = memory or AgentMemory()
        self._progress = progress
        self.elicit = elicit
        self.requests = 0
        self.adaptations: list[AdaptationRecord] = []
        self.outcomes: list[StageOutcome] = []
        self.notes: list[str] = []
        self._generators: dict[str, Any] = {}

    # ---------------------------------------------------------------- plumbing

    async def progress(self, message: str) -> None:
        log.info("agents[%s]: %s", self.workspace, message)
        if self._progress is not None:
            try:
                await self._progress(message)
            except Exception:  # progress must never fail the work
                log.debug("progress callback failed", exc_info=True)

    def note(self, text: str) -> None:
        self.notes.append(text)
        self.memory.event(text)

    async def llm(self, agent: str, messages: list[Message], *, tools: list[ToolSpec] | None = None,
                  json_reply: bool = False) -> LLMResponse:
        """One LLM call on behalf of ``agent`` (accounted under that agent's name)."""
        req = LLMRequest(
            messages=messages, tools=list(tools or []), tool_choice="auto" if tools else None,
            max_tokens=self.options.max_tokens, response_format="json" if json_reply else None,
            metadata={"agent": agent, "workspace": self.workspace},
        )
        return await self.backend_for(agent).acomplete(req)

    def generator(self, stage: str):
        from tapas_mcp.agents.generators import GENERATORS

        if stage not in self._generators:
            self._generators[stage] = GENERATORS[stage](self)
        return self._generators[stage]

    def code(self, stage: str) -> str | None:
        art = self.rt.store.artifact(self.workspace, stage)
        return art.text if art is not None else None

    def version(self, stage: str) -> int | None:
        return self.rt.store.current_versions(self.workspace).get(stage)

    # ---------------------------------------------------------------- the agent chain

    async def run_stage(self, stage: str, description: str | None, *, instruction: str | None = None) -> StageOutcome:
        """Let the stage's generator (re)write its part; the outcome is appended to ``outcomes``."""
        if description:
            self.memory.descriptions[stage] = description
        outcome = await self.generator(stage).generate(self.memory.descriptions.get(stage), instruction=instruction)
        self.outcomes.append(outcome)
        return outcome

    async def request(self, tool: str, requester: str, arguments: dict[str, str]) -> tuple[AdaptationRecord, str]:
        """A downstream agent (or the client) asks the upstream agent for a change.

        Returns the record and the text the requesting LLM receives as the tool result. The target
        agent applies or rejects the request; when applied, the stages between the target and the
        requester are regenerated against the new version (for the client: every later stage that
        exists). Bounded by ``options.recursion_limit`` requests per session.
        """
        target = "initial_state" if tool == "missing_objects" else "domain"
        if self.requests >= self.options.recursion_limit:
            rec = AdaptationRecord(tool=tool, requester=requester, target=target, arguments=arguments,
                                   decision="refused_recursion_limit",
                                   reason=f"recursion limit reached ({self.options.recursion_limit} agent-to-agent "
                                          "requests in this call)",
                                   version=self.version(target))
            self.adaptations.append(rec)
            self.note(f"{requester} -> {tool}{arguments}: refused, recursion limit {self.options.recursion_limit}")
            return rec, (f"refused: {rec.reason}. No further changes to the {target} are possible in this call; "
                         f"write your part with the current model.")
        self.requests += 1
        await self.progress(f"{requester} requests {tool}({', '.join(f'{k}={v!r}' for k, v in arguments.items())})"
                            f" from the {AGENT_FOR_STAGE[target]}")
        rec = await self.generator(target).adapt(tool, arguments, requester)
        self.adaptations.append(rec)
        self.memory.event(f"{requester} -> {tool}{arguments}: {rec.decision}"
                          + (f" ({rec.reason})" if rec.reason else ""))
        if rec.decision != "applied":
            verdict = "rejected" if rec.decision == "rejected" else "failed"
            return rec, (f"{verdict} by the {AGENT_FOR_STAGE[target]}: {rec.reason or 'no reason given'}. "
                         f"The {target} is unchanged (version {rec.version}); work with it.")
        parts = [f"applied by the {AGENT_FOR_STAGE[target]}: the {target} is now version {rec.version}."]
        t_idx = api.STAGES.index(target)
        r_stage = next((s for s, a in AGENT_FOR_STAGE.items() if a == requester), None)
        end = api.STAGES.index(r_stage) if r_stage else len(api.STAGES)
        for later in api.STAGES[t_idx + 1 : end]:
            if self.code(later) is None:
                continue
            out = await self.run_stage(
                later, None,
                instruction=(f"The {target} changed ({tool}: {arguments}). Update your part so that it uses the "
                             f"new {target} correctly; keep what still holds."),
            )
            parts.append(f"the {later} was regenerated against it: {out.status} (version {out.version}).")
        for st in api.STAGES[: end]:
            code = self.code(st)
            if code is not None and api.STAGES.index(st) >= t_idx:
                parts.append(f"Current {st} code:\n```python\n{code.strip()}\n```")
        return rec, "\n".join(parts)
