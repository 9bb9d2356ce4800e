"""The Validator agent (paper §IV-C): after execution, is the goal reached?

Deterministic check first (:func:`check_goal`): every goal atom that maps onto the world's
vocabulary (objects by name; predicates by name, else by name tokens and argument kinds through
``planning.mapping.predicates``: ``on_surface(pie, table)`` is the kitchen's ``(on pie table)``) must hold in
the final facts — and every negative goal atom must not. Those facts are the truth: an LLM verdict
of ``success`` is overruled when the facts deny a mappable goal atom (the log may claim what the
world does not show). The LLM is asked only when some goal cannot be observed (numeric conditions,
predicates the world has no geometry for); it judges those, and what nobody judged stays
``unverified`` (never counted as met). ``AtomCheck.judged_by`` says who judged each atom.

Verdicts: ``success`` | ``retry`` (corrective feedback for another attempt) | ``critical`` (notify
the user, stop). Without an LLM a missing atom is ``retry``; a goal object that fell off the table
(``(on-floor x)``) is ``critical`` (no skill picks from the floor).
"""

from __future__ import annotations

import itertools
import json
import logging
import re
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.execution import StepRecord, WorldView, match_object
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import AgentLLM, ask
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMBackend
from tapas_mcp.planning.mapping.predicates import (
    Extension,
    match_by_extension,
    match_predicate,
    predicate_tokens,
    world_spelling,
)
from tapas_mcp.planning.pddl.sexpr import read_atom
from tapas_mcp.world.vocabulary import WORLD_PREDICATES

__all__ = [
    "AtomCheck",
    "GoalCheck",
    "ModelPredicate",
    "Validator",
    "Verdict",
    "WorldChange",
    "check_goal",
    "extension_of",
    "ground_atom",
    "map_atom",
    "parse_validator_reply",
    "side_effects",
    "world_predicates",
]

log = logging.getLogger("tapas_mcp.agents.validator")

VerdictKind = Literal["success", "retry", "critical"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


JudgedBy = Literal["geometry", "llm", "unverified"]


class ModelPredicate(_M):
    """A predicate of the model as the goal check reads it: its own name (tokens matter) and the
    types of its parameters."""

    name: str
    types: list[str] = Field(default_factory=list)
    initial: list[list[str]] = Field(default_factory=list, description="the arguments of its atoms in the model's "
                                     "initial state (for a correspondence by extension)")
    domain: list[list[str]] = Field(default_factory=list, description="per parameter, the model's objects of its type")


class AtomCheck(_M):
    goal: str = Field(description="the goal atom in the model's own spelling; a negative goal as (not (...))")
    world_atom: str | None = Field(default=None, description="the same atom in the world's names; null: unmappable")
    negative: bool = False
    holds: bool | None = Field(default=None, description="null: neither the facts nor the LLM judged it")
    judged_by: JudgedBy = Field(default="unverified", description="geometry: checked against the world facts; "
                                "llm: the world cannot observe it, the LLM validator judged it; unverified: nobody")
    mapping: str = Field(default="", description="how the goal atom was mapped onto the world's vocabulary, or why not")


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

    @property
    def observed(self) -> bool:
        """At least one goal atom was checked against the world's geometry (or the goal has none)."""
        return not self.atoms or any(a.judged_by == "geometry" for a in self.atoms)

    def judged(self, verdict: Verdict) -> GoalCheck:
        """This check with the LLM validator's judgement of the atoms the world cannot observe."""
        atoms = []
        for a in self.atoms:
            if a.judged_by == "unverified" and a.goal in verdict.llm_judged:
                a = a.model_copy(update={"judged_by": "llm", "holds": verdict.llm_judged[a.goal]})
            atoms.append(a)
        return self.model_copy(update={"atoms": atoms, "unverified": [u for u in self.unverified
                                                                      if verdict.llm_judged.get(u) is not True]})


class Verdict(_M):
    verdict: VerdictKind
    feedback: str = ""
    source: Literal["facts", "llm", "facts+llm"] = "facts"
    llm_verdict: VerdictKind | None = Field(default=None, description="what the LLM said, if it was asked")
    overruled: bool = Field(default=False, description="the facts overruled the LLM (it said success while they deny "
                                                       "a goal atom, or while an object fell to the floor)")
    unverified: list[str] = Field(default_factory=list, description="goals neither the facts nor an LLM confirmed")
    llm_judged: dict[str, bool] = Field(default_factory=dict, description="the LLM's judgement of unmappable goals")


def world_predicates(view: WorldView, facts: Iterable[str] = ()) -> set[str]:
    """Predicates the world computes: from its skills' preconditions/effects and its current facts."""
    preds: set[str] = set()
    texts = [t for s in view.skills for t in (*s.preconditions, *s.effects)] + list(facts)
    for t in texts:
        for m in re.finditer(r"\(\s*([A-Za-z][\w\-]*)", t):
            if m.group(1) not in ("not", "and", "or"):
                preds.add(m.group(1))
    return preds


def extension_of(view: WorldView, model: ModelPredicate, reset_facts: Iterable[str]) -> tuple[Extension | None, str]:
    """The world predicate (or union over a type split) whose facts in the world's reset state agree
    with ``model``'s atoms in the model's initial state (``planning.mapping.predicates.match_by_extension``);
    the model's objects map onto the world's by name (:func:`match_object`), one to one; objects the
    world does not have are left out (the world does not describe them)."""
    names = view.names()
    seen: dict[str, str] = {}

    def obj(name: str) -> str | None:
        w = match_object(name, names)
        if w is not None and seen.setdefault(w, name) != name:
            raise ValueError(f"the model's objects {seen[w]} and {name} are both the world's {w}")
        return w

    try:
        domain = [[w for w in map(obj, d) if w is not None] for d in model.domain]
        facts = [m for m in ([obj(a) for a in args] for args in model.initial) if None not in m]
    except ValueError as exc:
        return None, f"{model.name}: no correspondence by extension ({exc})"
    if not all(domain):
        return None, f"{model.name}: the world has none of the objects one of its parameters ranges over"
    return match_by_extension(view.world, model.name, facts, domain, reset_facts,
                              lambda kind, o: view.accepts(kind, o))


def ground_atom(atom: str, view: WorldView, predicates: set[str],
                model: ModelPredicate | None = None,
                reset_facts: Iterable[str] | None = None) -> tuple[str | None, str]:
    """(the goal atom in the world's vocabulary, how it was mapped) or (None, why not).

    Objects by name (:func:`match_object`); the predicate by name when the world has it, else by
    name tokens and argument kinds (``planning.mapping.predicates.match_predicate``: ``on_surface(pie, table)``
    -> ``(on pie table)``, ``door_open(fridge)`` -> ``(is-open fridge)``), else by extension when
    the world's ``reset_facts`` are given (:func:`extension_of`: ``item_at(pie, table)`` is
    ``(on pie table)`` when the model's ``item_at`` facts at the start are the world's ``inside``/``on``
    facts after the reset), in the world's spelling (the tabletop's ``(on x table)`` is ``(on-table x)``).
    """
    read = read_atom(atom)  # the one PDDL reader; the spelling as written (camelCase names keep their words)
    if read is None:
        return None, "not a plain atom"
    pred, rest = read
    names = view.names()
    mapped = [match_object(a, names) for a in rest]
    unknown = [a for a, x in zip(rest, mapped) if x is None]
    if unknown:
        return None, f"no world object for {', '.join(unknown)}"
    objs: list[str] = [x for x in mapped if x is not None]
    if pred in predicates and view.world not in WORLD_PREDICATES:  # a world without a vocabulary: names only
        wp, how = pred, "same predicate"
    else:
        name, types = (model.name, model.types) if model else (pred, [])
        wp, how = match_predicate(view.world, name, len(objs), fits=lambda i, kind: view.accepts(kind, objs[i]),
                                  type_words=types)
        if wp is None:
            found = _objects_in_name(view, name, objs, types)
            if found is None and model is not None and model.initial and reset_facts is not None:
                ext, why = extension_of(view, model, reset_facts)
                if ext is None:
                    return None, f"{how}; {why}"
                wp = ext.world_predicate(objs, lambda kind, o: view.accepts(kind, o))
                if wp is None:
                    return None, f"{ext.describe()}, but {', '.join(objs)} fit none of its members"
                found = (wp, objs, ext.describe())
            if found is None:
                return None, how
            wp, objs, how = found
    wp, objs = world_spelling(view.world, wp, objs)
    return "(" + " ".join([wp, *objs]) + ")", how


def _objects_in_name(view: WorldView, name: str, objs: list[str],
                     types: list[str]) -> tuple[str, list[str], str] | None:
    """A predicate that names some of its objects (``on_table(pie)``, ``microwave_on()``,
    ``pie_on_table()``): the world atom with those objects put where their kinds fit, if exactly one
    placement matches."""
    toks = predicate_tokens(name)
    named = [(i, o) for i, o in enumerate(match_object(t, view.names()) if len(t) >= 3 else None for t in toks)
             if o is not None]
    if not named or len(named) + len(objs) > 3:
        return None
    rest = "-".join(t for i, t in enumerate(toks) if i not in {j for j, _ in named}) or "x"
    found: set[tuple[str, tuple[str, ...]]] = set()
    items = [("arg", o) for o in objs] + [("name", o) for _, o in named]
    for perm in itertools.permutations(range(len(items))):
        args_order = [i for i in perm if items[i][0] == "arg"]
        name_order = [i for i in perm if items[i][0] == "name"]
        if args_order != sorted(args_order) or name_order != sorted(name_order):
            continue  # the atom's arguments keep their order, and so do the objects of the name
        order = tuple(items[i][1] for i in perm)
        wp, _ = match_predicate(view.world, rest, len(order), fits=lambda i, kind, o=order: view.accepts(kind, o[i]),
                                type_words=types)
        if wp is not None:
            found.add((wp, order))
    if len(found) != 1:
        return None
    wp, order = found.pop()
    return wp, list(order), f"{name} -> {wp} with {', '.join(o for _, o in named)} from its name"


def map_atom(atom: str, view: WorldView, predicates: set[str]) -> str | None:
    """``(on red_block blue_block)`` -> ``(on red blue)``; None when the predicate or an object has no
    counterpart in the world (see :func:`ground_atom`)."""
    return ground_atom(atom, view, predicates)[0]


def check_goal(view: WorldView, facts: Iterable[str], atoms: Iterable[str], negative: Iterable[str] = (),
               unmapped: Iterable[str] = (), *, normalise: Callable[[str], str] | None = None,
               predicates: Mapping[str, ModelPredicate] | None = None,
               spelling: Mapping[str, str] | None = None, reset_facts: Iterable[str] | None = None) -> GoalCheck:
    """The deterministic check (see the module docstring).

    ``normalise`` is the spelling shared by goal atoms and facts (``ops.replan.world_atom``: the
    goal atoms come in it); facts, the world's predicates and mapped atoms are put in it too.
    ``predicates``: the model's predicates by their normalised name (their own names and parameter
    types help to match them to the world's, see :func:`ground_atom`). ``spelling``: each goal atom
    (as given) in the model's own spelling, shown as :attr:`AtomCheck.goal` and in ``unverified``
    (a negative one as ``(not (...))``). ``reset_facts``: the world's facts in the state the model's
    initial state describes (after the reset): a predicate no name maps is matched by extension.
    """
    norm = normalise or (lambda a: a)
    reset = None if reset_facts is None else [norm(f) for f in reset_facts]
    raw = list(facts)
    facts = {norm(f) for f in raw}
    preds = {norm(f"({p})").strip("()") for p in world_predicates(view, raw)}
    checks: list[AtomCheck] = []
    missing: list[str] = []
    unverified = [str(u) for u in unmapped]
    for neg, group in ((False, atoms), (True, negative)):
        for a in group:
            head = a.strip("() ").split(" ")[0]
            shown = (spelling or {}).get(a, a)
            shown = f"(not {shown})" if neg else shown
            w, how = ground_atom(a, view, preds, (predicates or {}).get(head), reset)
            w = norm(w) if w is not None else None
            if w is None:
                checks.append(AtomCheck(goal=shown, negative=neg, mapping=how))
                unverified.append(shown)
                continue
            holds = (w not in facts) if neg else (w in facts)
            checks.append(AtomCheck(goal=shown, world_atom=w, negative=neg, holds=holds, judged_by="geometry",
                                    mapping=how))
            if not holds:
                missing.append(("not " if neg else "") + w)
    checks += [AtomCheck(goal=str(u), mapping="not a plain atom (numeric, quantified, disjunctive ...)")
               for u in unmapped]
    return GoalCheck(atoms=checks, satisfied=not missing, missing=missing, unverified=unverified)


ChangeKind = Literal["door_open", "door_closed", "appliance_on", "appliance_off", "heated", "moved", "holding",
                     "fell", "other"]


class WorldChange(_M):
    """A change of the world between the start and the end of an execution that the goal did not ask for."""

    kind: ChangeKind
    fact: str | None = Field(default=None, description="the world fact that changed (the world's spelling)")
    change: Literal["added", "removed", "moved"]
    object: str | None = None
    text: str = Field(description="in words, e.g. 'the fridge was left open'")


#: predicates whose changes follow from others (the agent's place, clear tops, an empty hand, a door's
#: closed state) and are not reported on their own
_DERIVED = {"near", "clear", "handempty", "closed"}
_LOCATION = {"on", "inside", "on-table", "holding", "on-floor"}
_MOVED_M = 0.03


def _parts(atom: str) -> list[str]:
    return atom.strip("() ").split()


def side_effects(start: Iterable[str], end: Iterable[str], check: GoalCheck, *,
                 normalise: Callable[[str], str] | None = None,
                 start_positions: Mapping[str, Iterable[float]] | None = None,
                 end_positions: Mapping[str, Iterable[float]] | None = None) -> list[WorldChange]:
    """World facts that changed and are not in the goal: doors left open, appliances left on, items
    heated or moved that the goal does not place, an item left in the hand; and (from the objects'
    positions) items that moved with no fact to show it. Changes the goal implies are left out
    (its atoms, and the old place of an object the goal places)."""
    norm = normalise or (lambda a: a)
    raw_start, raw_end = {norm(f): f for f in start}, {norm(f): f for f in end}
    goal_pos = {a.world_atom for a in check.atoms if a.world_atom and not a.negative}
    goal_neg = {a.world_atom for a in check.atoms if a.world_atom and a.negative}
    placed = {_parts(a)[1] for a in goal_pos if len(_parts(a)) > 1 and _parts(a)[0] in _LOCATION}
    out: list[WorldChange] = []
    reported: set[str] = set()
    for change, facts in (("added", sorted(set(raw_end) - set(raw_start))),
                          ("removed", sorted(set(raw_start) - set(raw_end)))):
        for f in facts:
            p = _parts(f)
            pred, obj = p[0], (p[1] if len(p) > 1 else None)
            if pred in _DERIVED or (change == "added" and f in goal_pos) or (change == "removed" and f in goal_neg):
                continue
            if pred in _LOCATION and obj in placed and pred != "on-floor":
                continue
            fact = raw_end.get(f) or raw_start[f]
            raw = _parts(fact)  # the world's own spelling of the names
            kind, text = _describe(pred, *(raw[1:2] or [None]), raw[2:], change)
            out.append(WorldChange(kind=kind, fact=fact, change=change, object=(raw[1:2] or [None])[0],  # type: ignore[arg-type]
                                   text=text))
            if obj:
                reported.add(obj)
    for name, before in (start_positions or {}).items():
        after = (end_positions or {}).get(name)
        key = _parts(norm(f"(x {name})"))[1]  # the atoms' spelling of the name
        if after is None or key in placed or key in reported:
            continue
        d = sum((a - b) ** 2 for a, b in zip(after, before)) ** 0.5
        if d > _MOVED_M:
            out.append(WorldChange(kind="moved", change="moved", object=name,
                                   text=f"{name} moved {d:.2f} m (no fact changed)"))
    return out


def _describe(pred: str, obj: str | None, rest: list[str], change: str) -> tuple[str, str]:
    where = rest[0] if rest else None
    if pred == "is-open":
        return ("door_open", f"the {obj}'s door was left open") if change == "added" else (
            "door_closed", f"the {obj}'s door was closed (open at the start)")
    if pred == "is-on":
        return ("appliance_on", f"the {obj} was left on") if change == "added" else (
            "appliance_off", f"the {obj} was switched off (on at the start)")
    if pred == "heated" and change == "added":
        return "heated", f"{obj} was heated (the goal does not ask for it)"
    if pred == "holding" and change == "added":
        return "holding", f"{obj} is still in the hand"
    if pred == "on-floor" and change == "added":
        return "fell", f"{obj} fell to the floor"
    if pred in _LOCATION:
        place = f" {'in' if pred == 'inside' else 'on'} {where}" if where else (" on the table" if pred == "on-table"
                                                                              else "")
        return "moved", f"{obj} is {'now' if change == 'added' else 'no longer'}{place}"
    return "other", f"({' '.join([pred, *(x for x in [obj, *rest] if x)])}) {'now holds' if change == 'added' else 'no longer holds'}"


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
        self.llm = AgentLLM(backend, self.agent, workspace, max_tokens) if backend is not None else None

    async def review(self, check: GoalCheck, facts: list[str], steps: list[StepRecord], *, task: str | None = None,
                     can_retry: bool = True) -> Verdict:
        det = self._deterministic(check, facts)
        if self.llm is None or not check.unverified:  # the world observed every goal atom: the facts decide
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
        assert self.llm is not None
        det = "\n".join(f"- {c.goal} -> {c.world_atom}: " + ("holds" if c.holds else "DOES NOT HOLD")
                        + (" (negative goal)" if c.negative else "") for c in check.atoms if c.world_atom)
        user = render("validator.user", TASK=task, CHECKED=det or "(none mappable)",
                      UNVERIFIED=", ".join(check.unverified) or "none", FACTS=" ".join(facts) or "(none)",
                      LOG=_log_text(steps) or "(no steps)")
        return await ask(self.llm, system_prompt("validator"), user, parse_validator_reply)
