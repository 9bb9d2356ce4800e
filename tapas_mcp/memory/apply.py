"""Retrieve memories for a new task and let the LLM accept or decline each one.

The paper notes a failure mode of similarity retrieval: a memory that is *syntactically* close
but irrelevant to the task (e.g. "close the fridge" for a task that only mentions a fridge
magnet). Two guards: a configurable similarity threshold (``TAPAS_MEMORY_THRESHOLD``), and an
LLM decision per retrieved memory, with a reason, before an agent integrates it.

:func:`apply_memories` is a plain function an agent (e.g. the goal state generator) calls before
building its prompt; it returns which memories to integrate (``accepted``), which were declined
and why, and a ready-to-insert instruction block (:attr:`MemoryApplication.instructions`).
"""

from __future__ import annotations

import json
import logging
import re
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.llm import LLMRequest, Message, ToolSpec
from tapas_mcp.memory.store import MemoryStore, ScoredMemory

__all__ = ["MemoryDecision", "MemoryApplication", "apply_memories", "DECIDE_TOOL"]

log = logging.getLogger("tapas_mcp.memory.apply")


class MemoryDecision(BaseModel):
    """The verdict on one retrieved memory."""

    model_config = ConfigDict(extra="forbid")

    id: str
    summary: str
    details: str | None = None
    score: float
    accepted: bool
    reason: str = ""


class MemoryApplication(BaseModel):
    """What :func:`apply_memories` decided (results report it as "memories applied")."""

    model_config = ConfigDict(extra="forbid")

    threshold: float
    retrieved: list[MemoryDecision] = Field(default_factory=list, description="all memories above the threshold, with verdicts")
    llm_consulted: bool = False

    @property
    def accepted(self) -> list[MemoryDecision]:
        return [d for d in self.retrieved if d.accepted]

    @property
    def declined(self) -> list[MemoryDecision]:
        return [d for d in self.retrieved if not d.accepted]

    @property
    def instructions(self) -> str:
        """A block for the agent's prompt: the accepted memories, or '' when none."""
        if not self.accepted:
            return ""
        lines = ["Apply these corrections learned from earlier feedback (procedural memory):"]
        for d in self.accepted:
            lines.append(f"- {d.summary}" + (f" ({d.details})" if d.details else ""))
        return "\n".join(lines)


DECIDE_TOOL: dict[str, Any] = {
    "name": "decide_memories",
    "description": "Accept or decline each retrieved memory for the current task, with a one-sentence reason.",
    "parameters": {
        "type": "object",
        "properties": {
            "decisions": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "id": {"type": "string"},
                        "accept": {"type": "boolean"},
                        "reason": {"type": "string"},
                    },
                    "required": ["id", "accept", "reason"],
                },
            }
        },
        "required": ["decisions"],
    },
}

_SYSTEM = """\
You decide which stored corrections (procedural memories) apply to a new planning task.
A memory applies only if the situation it describes really occurs in the task (same kind of
object or activity, not merely a similar word). For each memory answer accept true/false and a
one-sentence reason. Call the tool decide_memories once with all decisions."""


def _parse_decisions(resp: Any) -> list[dict] | None:
    for call in getattr(resp, "tool_calls", None) or []:
        if call.name == DECIDE_TOOL["name"]:
            return list(call.arguments.get("decisions") or [])
    text = getattr(resp, "text", "") or ""
    m = re.search(r"\{.*\}|\[.*\]", text, re.S)
    if not m:
        return None
    try:
        data = json.loads(m.group(0))
    except ValueError:
        return None
    if isinstance(data, dict):
        data = data.get("decisions") or data.get("arguments", {}).get("decisions")
    return list(data) if isinstance(data, list) else None


def apply_memories(
    task: str,
    store: MemoryStore,
    llm: Any = None,
    *,
    agent: str | None = None,
    k: int = 5,
    threshold: float | None = None,
    context: str | None = None,
) -> MemoryApplication:
    """Retrieve memories for ``task`` (scope ``agent`` and global) and decide which to apply.

    ``llm`` (an :class:`tapas_mcp.llm.LLMBackend`) judges relevance; without one every memory
    above the threshold is accepted ("accepted by threshold"). The LLM is not called when nothing
    scores above the threshold. A memory the LLM does not mention is declined (conservative), and
    on an LLM error every memory is declined with the error as the reason, so a broken LLM cannot
    inject corrections silently.
    """
    thr = store.threshold if threshold is None else float(threshold)
    hits: list[ScoredMemory] = store.recall(task, k=k, threshold=thr, scope=agent)
    app = MemoryApplication(threshold=thr)
    if not hits:
        return app
    if llm is None:
        app.retrieved = [
            MemoryDecision(id=h.entry.id, summary=h.entry.summary, details=h.entry.details, score=h.score, accepted=True, reason="accepted by threshold (no LLM judge)")
            for h in hits
        ]
        return app

    listing = "\n".join(
        f"- id={h.entry.id} score={h.score:.2f}: {h.entry.summary}" + (f"\n  details: {h.entry.details}" if h.entry.details else "")
        for h in hits
    )
    user = f"Task:\n{task.strip()}\n"
    if context:
        user += f"\nContext:\n{context.strip()}\n"
    user += f"\nRetrieved memories:\n{listing}\n"
    req = LLMRequest(
        messages=[Message.system(_SYSTEM), Message.user(user)],
        tools=[ToolSpec(**DECIDE_TOOL)],
        tool_choice=DECIDE_TOOL["name"],
        metadata={"agent": agent or "memory"},
    )
    app.llm_consulted = True
    try:
        decisions = _parse_decisions(llm.complete(req))
        error = None if decisions is not None else "the LLM gave no decisions"
    except Exception as exc:  # LLM failures are data here
        log.warning("memory decision failed: %s", exc)
        decisions, error = None, f"LLM error: {type(exc).__name__}: {exc}"
    verdict = {str(d.get("id")): d for d in decisions or [] if isinstance(d, dict)}
    for h in hits:
        d = verdict.get(h.entry.id)
        if d is None:
            accepted, reason = False, error or "not judged by the LLM (declined to be safe)"
        else:
            accepted, reason = bool(d.get("accept")), str(d.get("reason") or "")
        app.retrieved.append(
            MemoryDecision(id=h.entry.id, summary=h.entry.summary, details=h.entry.details, score=h.score, accepted=accepted, reason=reason)
        )
    return app
