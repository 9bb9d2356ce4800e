"""The Intent Checker: does the plan do what the user meant? (critic contract: σ and feedback)

It sees the natural-language task, the plan as numbered instructions (the deterministic template of
:mod:`~tapas_mcp.agents.translator`), the final state computed by simulating the plan in the model
(given by the caller, never produced by an LLM) and the model's goals, and names every requirement
the text states that the final state or the plan violates.
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.critic import parse_verdict
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.translator import Instruction
from tapas_mcp.agents.turns import ask

if TYPE_CHECKING:  # pragma: no cover
    from tapas_mcp.agents.session import AgentSession

__all__ = ["IntentChecker", "IntentVerdict", "IntentRound", "IntentCheck", "parse_intent"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class IntentVerdict(_M):
    score: float = Field(ge=0.0, le=1.0)
    violated: list[str] = Field(default_factory=list, description="requirements of the text the plan breaks")
    feedback: str = ""
    parsed: bool = True

    def ok(self, tau: float) -> bool:
        return self.parsed and not self.violated and self.score >= tau


class IntentRound(_M):
    """One check of one plan."""

    goal_version: int | None = None
    plan_length: int = 0
    score: float
    violated: list[str] = Field(default_factory=list)
    feedback: str = ""
    final_state: list[str] = Field(default_factory=list, description="facts after simulating the plan (the model's)")


class IntentCheck(_M):
    """plan_task's check of the plan against the user's text (``intent_check`` in the result)."""

    verdict: Literal["satisfied", "revised", "violated", "not_run"] = Field(
        description="satisfied: the first plan does what the text says; revised: the goal was revised until it "
                    "did; violated: a requirement still fails (see `note`); not_run: no plan was checked (see `note`)")
    violated: list[str] = Field(default_factory=list, description="requirements the final plan still violates")
    rounds: int = Field(default=0, description="checks made (each revision adds one)")
    revisions: int = Field(default=0, description="goal revisions the checks caused")
    history: list[IntentRound] = Field(default_factory=list)
    note: str | None = None


_JSON_LIST = re.compile(r'"violated"\s*:\s*(\[.*?\])', re.S)


def parse_intent(text: str) -> IntentVerdict:
    """``{"score", "violated", "feedback"}``; unreadable -> score 0, not parsed (never a pass)."""
    base = parse_verdict(text)
    violated: list[str] = []
    m = _JSON_LIST.search(text or "")
    if m:
        try:
            violated = [str(v) for v in json.loads(m.group(1)) if str(v).strip()]
        except ValueError:
            violated = []
    return IntentVerdict(score=base.score, violated=violated, feedback=base.feedback, parsed=base.parsed)


class IntentChecker:
    agent = "intent_checker"

    def __init__(self, session: "AgentSession") -> None:
        self.session = session

    async def check(self, *, descriptions: dict[str, str], instructions: list[Instruction], final_state: list[str],
                    goals: list[str]) -> IntentVerdict:
        s = self.session
        task = "\n".join(f"- {k.replace('_', ' ')}: {v.strip()}" for k, v in descriptions.items() if v)
        plan = "\n".join(f"{i.index + 1}. {i.text}" for i in instructions) or "(empty plan: the goal holds initially)"
        state = "\n".join(f"- {f}" for f in final_state) or "(no fact holds)"
        user = render("intent_checker.user", TASK=task, DIALOGUE=s.memory.facts_text(), PLAN=plan, STATE=state,
                      GOALS="\n".join(f"- {g}" for g in goals) or "(none)")
        return await ask(s.llm(self.agent), system_prompt(self.agent, tau=s.options.tau), user, parse_intent)


def revision_instruction(verdict: IntentVerdict, rounds: int) -> str:
    """The feedback the Goal Generator receives after a violated check."""
    return render("intent_checker.revision", ROUND=rounds, FEEDBACK=verdict.feedback,
                  VIOLATED="\n".join(f"- {v}" for v in verdict.violated) or "- (see the feedback)")
