"""The Critic: an LLM call with a rubric (correctness, coherence, completeness) -> σ and feedback."""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING

from tapas_mcp.agents.models import CriticVerdict
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import ask

if TYPE_CHECKING:  # pragma: no cover
    from tapas_mcp.agents.session import AgentSession

__all__ = ["Critic", "parse_verdict", "json_object"]

_JSON_OBJ = re.compile(r"\{.*\}", re.S)


def json_object(text: str) -> dict | None:
    """The JSON object of a reply (fenced or bare; None when there is none)."""
    raw = (text or "").strip()
    fenced = re.search(r"```(?:json)?\s*(.*?)```", raw, re.S)
    if fenced:
        raw = fenced.group(1).strip()
    m = _JSON_OBJ.search(raw)
    try:
        data = json.loads(m.group(0) if m else raw)
    except ValueError:
        return None
    return data if isinstance(data, dict) else None


def parse_verdict(text: str) -> CriticVerdict:
    """``{"score": σ, "feedback": "..."}`` from the critic's reply (fenced or bare JSON).

    An unreadable reply scores 0 (so the generator refines) and says why in the feedback.
    """
    data = json_object(text)
    try:
        score = float(data["score"])  # type: ignore[index]
    except (ValueError, TypeError, KeyError, AttributeError):
        return CriticVerdict(score=0.0, feedback=f"(the critic's reply was not the expected JSON: {text[:200]!r})",
                             parsed=False)
    if score != score:  # NaN
        score = 0.0
    return CriticVerdict(score=min(1.0, max(0.0, score)), feedback=str(data.get("feedback") or ""))


class Critic:
    """Reviews one stage's code against its task and the questions the agents asked the user with the
    answers (read from the session's memory when it reviews, so an answer given during this generation
    counts); see ``resources/prompts/critic.md``."""

    agent = "critic"

    def __init__(self, session: "AgentSession") -> None:
        self.session = session

    async def review(self, *, author: str, stage: str, task: str, code: str, context: str) -> CriticVerdict:
        s = self.session
        user = render("critic.user", STAGE=stage, AUTHOR=author, TASK=task.strip(), CONTEXT=context.strip(),
                      DIALOGUE=s.memory.facts_text(), CODE=code.strip())
        return await ask(s.llm(self.agent), system_prompt("critic", tau=s.options.tau), user, parse_verdict)
