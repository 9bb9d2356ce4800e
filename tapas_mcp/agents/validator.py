"""The Validator agent (paper §IV-C): after execution, is the goal reached?

Deterministic check first (:func:`check_goal`): every goal atom that maps onto the world's
vocabulary (predicates the world computes from geometry, objects the world has) must hold in the
final facts — and every negative goal atom must not. Those facts are the truth: an LLM verdict of
``success`` is overruled when the facts deny a mappable goal atom (the log may claim what the world
does not show). Goals that do not map (numeric conditions, predicates the world has no geometry
for) are judged by the LLM, or reported as unverified.

Verdicts: ``success`` | ``retry`` (corrective feedback for another attempt) | ``critical`` (notify
the user, stop). Without an LLM a missing atom is ``retry``; a goal object that fell off the table
(``(on-floor x)``) is ``critical`` (no skill picks from the floor).
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.executor import StepRecord, WorldView, match_object
from tapas_mcp.agents.prompts import system_prompt
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMBackend, LLMRequest, Message

__all__ = [
    "AtomCheck",
    "GoalCheck",
    "Validator",
    "Verdict",
    "check_goal",
    "map_atom",
    "parse_validator_reply",
    "world_predicates",
]

log = logging.getLogger("tapas_mcp.agents.validator")

VerdictKind = Literal["success", "retry", "critical"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AtomCheck(_M):
    goal: str = Field(description="the goal atom in the model's names (normalised predicate)")
    world_atom: str | None = Field(default=None, description="the same atom in the world's names; null: unmappable")
    negative: bool = False
    holds: bool | None = Field(default=None, description="null: not checkable from the facts")


class GoalCheck(_M):
    """The deterministic goal check against the world facts."""

    atoms: list[AtomCheck] = Field(default_factory=list)
    satisfied: bool = Field(description="every mappable goal atom holds (negative ones do not)")
    missing: list[str] = Field(default_factory=list, description="mappable goal atoms the facts deny")
    unverified: list[str] = Field(default_factory=list, description="goals that could not be checked from the facts")

    @property
    def complete(self) -> bool:
        """Satisfied and nothing left unverified."""
        return self.satisfied and not self.unverified


class Verdict(_M):
    verdict: VerdictKind
    feedback: str = ""
    source: Literal["facts", "llm", "facts+llm"] = "facts"
    llm_verdict: VerdictKind | None = Field(default=None, description="what the LLM said, if it was asked")
    overruled: bool = Field(default=False, description="the facts overruled the LLM (it said success while they deny "
                                                       "a goal atom, or retry while every goal atom holds)")
    unverified: list[str] = Field(default_factory=list, description="goals neither the facts nor an LLM confirmed")
    llm_judged: dict[str, bool] = Field(default_factory=dict, description="the LLM's judgement of unmappable goals")


_ATOM = re.compile(r"^\(\s*([^\s()]+)((?:\s+[^\s()]+)*)\s*\)$")


def world_predicates(view: WorldView, facts: Iterable[str] = ()) -> set[str]:
    """Predicates the world computes: from its skills' preconditions/effects and its current facts."""
    preds: set[str] = set()
    texts = [t for s in view.skills for t in (*s.preconditions, *s.effects)] + list(facts)
    for t in texts:
        for m in re.finditer(r"\(\s*([A-Za-z][\w\-]*)", t):
            if m.group(1) not in ("not", "and", "or"):
                preds.add(m.group(1))
    return preds


def map_atom(atom: str, view: WorldView, predicates: set[str]) -> str | None:
    """``(on red_block blue_block)`` -> ``(on red blue)``; None when the predicate or an object has no
    counterpart in the world."""
    m = _ATOM.match(atom.strip())
    if not m:
        return None
    pred, rest = m.group(1), m.group(2).split()
    if pred not in predicates:
        return None
    names = view.names()
    mapped = [match_object(a, names) for a in rest]
    if any(x is None for x in mapped):
        return None
    return "(" + " ".join([pred, *mapped]) + ")"  # type: ignore[list-item]


def check_goal(view: WorldView, facts: Iterable[str], atoms: Iterable[str], negative: Iterable[str] = (),
               unmapped: Iterable[str] = (), *, normalise: Callable[[str], str] | None = None) -> GoalCheck:
    """The deterministic check (see the module docstring).

    ``normalise`` is the spelling shared by goal atoms and facts (``ops.replan.world_atom``: the
    goal atoms come in it); facts, the world's predicates and mapped atoms are put in it too.
    """
    norm = normalise or (lambda a: a)
    raw = list(facts)
    facts = {norm(f) for f in raw}
    preds = {norm(f"({p})").strip("()") for p in world_predicates(view, raw)}
    checks: list[AtomCheck] = []
    missing: list[str] = []
    unverified = [str(u) for u in unmapped]
    for neg, group in ((False, atoms), (True, negative)):
        for a in group:
            w = map_atom(a, view, preds)
            w = norm(w) if w is not None else None
            if w is None:
                checks.append(AtomCheck(goal=a, negative=neg))
                unverified.append(("not " if neg else "") + a)
                continue
            holds = (w not in facts) if neg else (w in facts)
            checks.append(AtomCheck(goal=a, world_atom=w, negative=neg, holds=holds))
            if not holds:
                missing.append(("not " if neg else "") + w)
    return GoalCheck(atoms=checks, satisfied=not missing, missing=missing, unverified=unverified)


def parse_validator_reply(text: str) -> dict[str, Any] | None:
    """``{"verdict", "feedback", "unverified"}`` from the reply (fenced or bare JSON), else None."""
    raw = (text or "").strip()
    fenced = re.search(r"```(?:json)?\s*(.*?)```", raw, re.DOTALL)
    if fenced:
        raw = fenced.group(1).strip()
    m = re.search(r"\{.*\}", raw, re.DOTALL)
    try:
        data = json.loads(m.group(0) if m else raw)
    except (ValueError, TypeError):
        return None
    if not isinstance(data, dict) or data.get("verdict") not in ("success", "retry", "critical"):
        return None
    return data


def _log_text(steps: list[StepRecord], limit: int = 60) -> str:
    lines = []
    for s in steps[-limit:]:
        calls = "; ".join(f"{c.skill}({', '.join(f'{k}={v}' for k, v in c.args.items())}) -> "
                          + ("ok" if c.success else f"FAILED {c.error}") for c in s.calls)
        lines.append(f"- [{s.status}] plan {s.plan} step {s.index + 1} {s.step}: {s.instruction} | {calls or 'no skill'}"
                     + (f" | {s.error}: {s.reason}" if s.status == "failed" else (f" | {s.summary}" if s.summary else "")))
    return "\n".join(lines)


class Validator:
    """Reviews an execution (agent name ``validator``)."""

    agent = "validator"

    def __init__(self, backend: LLMBackend | None = None, *, max_tokens: int | None = None,
                 workspace: str | None = None) -> None:
        self.backend = backend
        self.max_tokens = max_tokens
        self.workspace = workspace

    async def review(self, check: GoalCheck, facts: list[str], steps: list[StepRecord], *, task: str | None = None,
                     can_retry: bool = True) -> Verdict:
        det = self._deterministic(check, facts)
        if self.backend is None:
            return det
        try:
            data = await self._ask(check, facts, steps, task)
        except TapasError as exc:
            log.warning("validator LLM failed: %s", exc)
            det.feedback = (det.feedback + f" (the validator's LLM failed: {exc.code}; the facts decided)").strip()
            return det
        if data is None:
            det.feedback = (det.feedback + " (the validator's reply was not the expected JSON; the facts decided)").strip()
            return det
        llm_v: str = data["verdict"]
        feedback = str(data.get("feedback") or "")[:2000]
        judged = {str(k): bool(v) for k, v in (data.get("unverified") or {}).items()} if isinstance(
            data.get("unverified"), Mapping) else {}
        still = [u for u in check.unverified if judged.get(u) is not True]
        if llm_v == "success" and not check.satisfied:
            return Verdict(verdict="retry", source="facts+llm", llm_verdict="success", overruled=True,
                           feedback=("the facts deny goal atoms the execution was meant to reach: "
                                     + ", ".join(check.missing) + (f". LLM: {feedback}" if feedback else "")),
                           unverified=still, llm_judged=judged)
        if llm_v == "retry" and check.complete:  # every goal atom is checked and holds: nothing to retry for
            return Verdict(verdict="success", source="facts+llm", llm_verdict="retry", overruled=True,
                           feedback=f"every goal atom holds in the world facts (the LLM asked to retry: {feedback})")
        if llm_v == "success" and det.verdict == "critical":
            return det.model_copy(update={"source": "facts+llm", "llm_verdict": "success", "overruled": True})
        if llm_v == "success" and any(judged.get(u) is False for u in check.unverified):
            llm_v = "retry"
        return Verdict(verdict=llm_v, feedback=feedback or det.feedback, source="llm" if check.satisfied else "facts+llm",
                       llm_verdict=data["verdict"], unverified=still if llm_v == "success" else check.unverified,
                       llm_judged=judged)

    def _deterministic(self, check: GoalCheck, facts: list[str]) -> Verdict:
        goal_objs = {a for c in check.atoms if c.world_atom for a in c.world_atom.strip("()").split()[1:]}
        fallen = sorted({f.strip("()").split()[1] for f in facts
                         if f.startswith("(on-floor ") and (not goal_objs or f.strip("()").split()[1] in goal_objs)})
        if fallen and not check.satisfied:
            return Verdict(verdict="critical", feedback=(f"{', '.join(fallen)} fell off the table; no skill can pick "
                                                         "from the floor: the user must put it back"),
                           unverified=check.unverified)
        if not check.satisfied:
            return Verdict(verdict="retry", feedback="goal atoms not reached (facts from geometry): "
                                                     + ", ".join(check.missing), unverified=check.unverified)
        return Verdict(verdict="success", feedback="every checkable goal atom holds in the world facts"
                       + (f"; unverified: {', '.join(check.unverified)}" if check.unverified else ""),
                       unverified=check.unverified)

    async def _ask(self, check: GoalCheck, facts: list[str], steps: list[StepRecord], task: str | None):
        assert self.backend is not None
        det = "\n".join(f"- {c.goal} -> {c.world_atom}: " + ("holds" if c.holds else "DOES NOT HOLD")
                        + (" (negative goal)" if c.negative else "") for c in check.atoms if c.world_atom)
        user = ((f"Task: {task}\n\n" if task else "")
                + "Goal atoms checked against the world facts:\n" + (det or "(none mappable)") + "\n\n"
                + "Goals that could not be checked automatically: " + (", ".join(check.unverified) or "none") + "\n\n"
                + "Final world facts: " + " ".join(facts) + "\n\n"
                + "Execution log:\n" + (_log_text(steps) or "(no steps)") + "\n\nReply with the JSON object only.")
        req = LLMRequest(messages=[Message.system(system_prompt("validator")), Message.user(user)],
                         response_format="json", max_tokens=self.max_tokens,
                         metadata={"agent": self.agent, "workspace": self.workspace})
        resp = await self.backend.acomplete(req)
        return parse_validator_reply(resp.text)
