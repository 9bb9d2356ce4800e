"""The Intent Checker: does the plan do what the user meant? (critic contract: σ and feedback)

It sees the natural-language task, the questions the agents asked the user with the answers, the
plan step by step with what each step added and deleted (the trajectory), the final state, the side
effects (what the plan changed that no goal condition mentions) and the model's goals, all computed
by simulating the plan in the model (a :class:`Simulation` given by the caller, never produced by an
LLM). It names every requirement of the text the plan violates, every step that breaks a sentence of
the domain description (by its number and action; the step's simulated changes are attached from the
simulation, not from the reply) and every side effect the text does not settle (a question for the
user, asked through the Goal Generator's ``ask_user`` mechanism).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.critic import json_object, parse_verdict
from tapas_mcp.agents.models import Question, Stage
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.translator import Instruction
from tapas_mcp.agents.turns import ask

if TYPE_CHECKING:  # pragma: no cover
    from tapas_mcp.agents.session import AgentSession

__all__ = ["IntentChecker", "IntentVerdict", "IntentRound", "IntentCheck", "parse_intent", "Simulation", "SimStep",
           "FlawedStep", "Unsettled", "side_effects", "plan_text", "revision_instruction", "unsettled_questions", "revision", "evidence",
           "MAX_DETAILED_STEPS", "MAX_PLAN_LINES"]

#: the checker's view of the plan: steps with their changes, then only the first use of each action;
#: step lines in all; facts listed per change of a step; side effects; final-state facts
MAX_DETAILED_STEPS = 60
MAX_PLAN_LINES = 200
MAX_LISTED = 8
MAX_SIDE_EFFECTS = 60
MAX_STATE_FACTS = 400


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ------------------------------------------------------------------------------------ the simulation


class SimStep(_M):
    """One simulated step: what it added and deleted (numeric: the new value added, the old deleted)."""

    index: int
    action: str
    args: list[str] = Field(default_factory=list)
    added: list[str] = Field(default_factory=list)
    deleted: list[str] = Field(default_factory=list)

    def call(self) -> str:
        return f"{self.action}({', '.join(self.args)})"

    def changes(self) -> str:
        """``adds a, b; deletes c; sets f(x) 0 -> 1`` (each list cut at MAX_LISTED)."""
        old = {a: v for a, v in map(_split, self.deleted) if v is not None}
        new = {a: v for a, v in map(_split, self.added) if v is not None}
        sets = [f"{a} {old.get(a, '?')} -> {v}" for a, v in new.items()]
        sets += [f"{a} {v} -> ?" for a, v in old.items() if a not in new]
        parts = [f"{verb} {_listed(items)}" for verb, items in (
            ("adds", [x for x in self.added if _split(x)[1] is None]),
            ("deletes", [x for x in self.deleted if _split(x)[1] is None]), ("sets", sets)) if items]
        return "; ".join(parts) or "changes nothing"


class Simulation(_M):
    """What the plan does in the model (the ``simulate`` sandbox job)."""

    initial: list[str] = Field(default_factory=list)
    final: list[str] = Field(default_factory=list)
    steps: list[SimStep] = Field(default_factory=list)
    truncated: bool = False


def _split(fact: str) -> tuple[str, str | None]:
    """``f(a) = 3`` -> (``f(a)``, ``3``); a Boolean atom -> (atom, None)."""
    atom, eq, value = fact.partition(" = ")
    return (atom, value) if eq else (fact, None)


def _listed(items: Sequence[str], limit: int = MAX_LISTED) -> str:
    more = f" (+{len(items) - limit} more)" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def _mentioned(atom: str, goals: Sequence[str]) -> bool:
    """Does a goal condition mention ``atom`` (the ground atom, or its fluent under a quantifier)?"""
    flat = atom.replace(" ", "")
    exact = re.compile(rf"(?<![\w-]){re.escape(flat)}(?![\w-])")
    name = re.compile(rf"(?<![\w-]){re.escape(atom.split('(')[0])}\(")
    for g in goals:
        if exact.search(g.replace(" ", "")):
            return True
        if re.search(r"\b(?:forall|exists)\b", g, re.I) and name.search(g):
            return True
    return False


def side_effects(sim: Simulation, goals: Sequence[str]) -> list[str]:
    """What the plan changes that no goal condition mentions, ``atom: before -> after``
    (``f(a): false -> true``, ``f(a): 0 -> 2``): the facts true at the end first, then those no longer true."""
    before = dict(map(_split, sim.initial))
    after = dict(map(_split, sim.final))

    out = []
    for a, v in after.items():  # true (or valued) at the end
        if not (a in before and before[a] == v) and not _mentioned(a, goals):
            out.append(f"{a}: false -> true" if v is None else f"{a}: {before.get(a) or '?'} -> {v}")
    for a, v in before.items():  # no longer true
        if a not in after and not _mentioned(a, goals):
            out.append(f"{a}: true -> false" if v is None else f"{a}: {v} -> ?")
    return out


def plan_text(instructions: Sequence[Instruction], sim: Simulation) -> str:
    """The plan for the checker: ``n. action(args) — instruction`` and the step's changes below it.
    Long plans are cut with a note: after MAX_DETAILED_STEPS steps the changes are shown only for the
    first use of an action, after MAX_PLAN_LINES lines only those first uses are listed (so every
    action of the plan is shown with its changes at least once)."""
    if not instructions:
        return "(empty plan: the goal holds initially)"
    lines: list[str] = []
    seen: set[str] = set()
    skipped = 0
    for i, ins in enumerate(instructions):
        st = sim.steps[i] if i < len(sim.steps) else None
        first = st is not None and st.action not in seen
        if st is not None:
            seen.add(st.action)
        if i >= MAX_PLAN_LINES and not first:
            skipped += 1
            continue
        if skipped:
            lines.append(f"   ... ({skipped} step(s) not shown)")
            skipped = 0
        lines.append(f"{i + 1}. {st.call() if st else ins.action}: {ins.text}")
        if st is not None and (i < MAX_DETAILED_STEPS or first):
            lines.append(f"   {st.changes()}")
    if skipped:
        lines.append(f"   ... ({skipped} step(s) not shown)")
    n = len(instructions)
    if n > MAX_DETAILED_STEPS:
        lines.append(f"(the plan has {n} steps: after step {MAX_DETAILED_STEPS} the changes are shown only where an "
                     f"action is used for the first time" + (f"; after step {MAX_PLAN_LINES} only those steps are "
                                                             "listed" if n > MAX_PLAN_LINES else "") + ")")
    if len(sim.steps) < n:
        lines.append(f"(the simulation recorded the changes of the first {len(sim.steps)} steps only)")
    return "\n".join(lines)


def _bounded(items: Sequence[str], limit: int, empty: str) -> str:
    lines = [f"- {x}" for x in items[:limit]]
    if len(items) > limit:
        lines.append(f"- ... ({len(items) - limit} more not shown)")
    return "\n".join(lines) or empty


# ------------------------------------------------------------------------------------ the verdict


class FlawedStep(_M):
    """A step of the plan that breaks a sentence of the domain description."""

    step: int = Field(description="1-based, as the checker was shown")
    action: str = ""
    why: str = ""
    changes: str = Field(default="", description="what the simulation says the step changed")

    def text(self) -> str:
        seen = f" [simulated: {self.changes}]" if self.changes else ""
        return f"step {self.step} {self.action}: {self.why}{seen}".strip()


class Unsettled(_M):
    """A side effect the text does not settle (allowed or not): a question for the user."""

    effect: str
    question: str = ""


class IntentVerdict(_M):
    score: float = Field(ge=0.0, le=1.0)
    violated: list[str] = Field(default_factory=list, description="requirements of the text the plan breaks")
    steps: list[FlawedStep] = Field(default_factory=list)
    unsettled: list[Unsettled] = Field(default_factory=list)
    feedback: str = ""
    parsed: bool = True

    def ok(self, tau: float) -> bool:
        return self.parsed and not self.violated and not self.steps and not self.unsettled and self.score >= tau

    def problems(self) -> list[str]:
        """Everything the verdict finds wrong, one line each."""
        return [*self.violated, *(s.text() for s in self.steps),
                *(f"unsettled side effect: {u.effect}" for u in self.unsettled)]


class IntentRound(_M):
    """One check of one plan."""

    goal_version: int | None = None
    plan_length: int = 0
    score: float
    violated: list[str] = Field(default_factory=list)
    steps: list[str] = Field(default_factory=list, description="flawed steps: number, action, why, simulated changes")
    unsettled: list[str] = Field(default_factory=list, description="side effects the text does not settle")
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


def _int(v: Any) -> int | None:
    try:
        return int(str(v).strip().lstrip("#").split()[0])
    except (ValueError, IndexError):
        return None


def parse_intent(text: str) -> IntentVerdict:
    """``{"score", "violated", "steps", "unsettled", "feedback"}``; unreadable -> score 0, not parsed (never
    a pass); entries of the lists that are not readable are dropped."""
    base = parse_verdict(text)
    data = json_object(text) or {}

    def entries(key: str) -> list[Any]:
        v = data.get(key)
        return v if isinstance(v, list) else []

    violated = [str(v) for v in entries("violated") if str(v).strip()]
    steps = []
    for e in entries("steps"):
        if isinstance(e, dict) and _int(e.get("step")) is not None:
            steps.append(FlawedStep(step=_int(e["step"]), action=str(e.get("action") or ""),
                                    why=str(e.get("why") or "")[:600]))
    unsettled = []
    for e in entries("unsettled"):
        effect = (e.get("effect") if isinstance(e, dict) else e) or ""
        if str(effect).strip():
            unsettled.append(Unsettled(effect=str(effect)[:300], question=str((e.get("question") if isinstance(
                e, dict) else "") or "")[:500]))
    return IntentVerdict(score=base.score, violated=violated, steps=steps, unsettled=unsettled,
                         feedback=base.feedback, parsed=base.parsed)


def _attach(steps: list[FlawedStep], sim: Simulation) -> list[FlawedStep]:
    """Name each flawed step by the simulation's step (its call and changes): by its number, else by
    the first step of the named action; a step the plan does not have is kept as the checker said."""
    out = []
    for f in steps:
        st = sim.steps[f.step - 1] if 1 <= f.step <= len(sim.steps) else None
        if st is None or (f.action and f.action.split("(")[0].strip().lower() != st.action.lower()):
            named = f.action.split("(")[0].strip().lower()
            alt = next((k for k, s in enumerate(sim.steps) if s.action.lower() == named), None) if named else None
            st = sim.steps[alt] if alt is not None else st
            f = f.model_copy(update={"step": alt + 1}) if alt is not None else f
        out.append(f.model_copy(update={"action": st.call(), "changes": st.changes()}) if st is not None else f)
    return out


class IntentChecker:
    agent = "intent_checker"

    def __init__(self, session: "AgentSession") -> None:
        self.session = session

    async def check(self, *, descriptions: dict[str, str], instructions: list[Instruction], simulation: Simulation,
                    goals: list[str]) -> IntentVerdict:
        s = self.session
        task = "\n".join(f"- {k.replace('_', ' ')}: {v.strip()}" for k, v in descriptions.items() if v)
        user = render("intent_checker.user", TASK=task, DIALOGUE=s.memory.facts_text(),
                      PLAN=plan_text(instructions, simulation),
                      STATE=_bounded(simulation.final, MAX_STATE_FACTS, "(no fact holds)"),
                      SIDE_EFFECTS=_bounded(side_effects(simulation, goals), MAX_SIDE_EFFECTS, "(none)"),
                      GOALS="\n".join(f"- {g}" for g in goals) or "(none)")
        verdict = await ask(s.llm(self.agent), system_prompt(self.agent, tau=s.options.tau), user, parse_intent)
        return verdict.model_copy(update={"steps": _attach(verdict.steps, simulation)})


# ------------------------------------------------------------------------------------ what follows a verdict


def _slug(text: str) -> str:
    return re.sub(r"_+", "_", re.sub(r"\W", "_", text.lower())).strip("_")


def unsettled_questions(verdict: IntentVerdict) -> list[Question]:
    """One question per unsettled side effect; its id comes from the effect, so a side effect the user
    has answered is not asked again (the answer is in the agents' memory)."""
    out: dict[str, Question] = {}
    for u in verdict.unsettled:
        qid = ("allow_" + _slug(u.effect))[:64].rstrip("_") or "allow_side_effect"
        out.setdefault(qid, Question(id=qid, question=u.question.strip() or render(
            "intent_checker.revision", "question", EFFECT=u.effect)))
    return list(out.values())


def revision_instruction(verdict: IntentVerdict, rounds: int, *, answers: str = "", ask: bool = True) -> str:
    """The instruction the Goal Generator receives after a violated check (``answers``: the user's
    answers about the unsettled side effects; ``ask``: False when nobody can be asked)."""
    unsettled = "\n".join(f"- {u.effect}" for u in verdict.unsettled)
    return render("intent_checker.revision", "revise", ROUND=rounds, FEEDBACK=verdict.feedback,
                  VIOLATED="\n".join(f"- {v}" for v in verdict.violated) or
                  ("" if verdict.steps or verdict.unsettled else "- (see the feedback)"),
                  STEPS="\n".join(f"- {s.text()}" for s in verdict.steps),
                  ANSWERED=unsettled if answers else "", ANSWERS=answers,
                  UNASKED=unsettled if not answers and not ask else "")


async def revision(session: "AgentSession", verdict: IntentVerdict, rounds: int) -> str:
    """The Goal Generator's instruction after ``verdict``. The side effects the check found unsettled
    are first put to the user by the Goal Generator (its ask mechanism: answered from memory,
    elicited, or the work is suspended with ``NeedsInput`` and continues here with the answers);
    with the ask policy ``never`` the instruction says to choose and record an assumption."""
    asking = session.options.ask != "never"
    questions = unsettled_questions(verdict) if asking else []
    got = await session.generator(Stage.GOAL).ask(questions, render("intent_checker.revision", "why")) \
        if questions else {}
    answers = "\n".join(f"- {q.question} -> {got[q.id]!r}" for q in questions)
    return revision_instruction(verdict, rounds, answers=answers, ask=asking)


def evidence(verdict: IntentVerdict, rounds: int) -> str:
    """What a change request made during the revision carries: the flawed steps as simulated."""
    if not verdict.steps:
        return ""
    return render("intent_checker.revision", "evidence", ROUND=rounds, STEPS="; ".join(s.text() for s in verdict.steps))
