"""The Action Executor agent (paper §IV-C): one translated plan step at a time, as a sub-goal.

A generated domain's actions need not match the robot's skills (``put_block_onto(x, y)``,
``move(b, from, to)``, ``unstack(a, b)`` against ``pick`` / ``place``), so every step is grounded
anew against the skill library and the world's current facts. Deterministic first: the mapper
below grounds every step it can ground unambiguously (no LLM call); the LLM is asked only when its
grounding would be a guess (``_Plan.ambiguous``: arguments that name nothing in the world, objects or
intent read from the text only, a choice the state does not settle) or when a mapped skill fails
and the mapper's repairs do not fix it. ``StepRecord.grounded_by`` says which path did it
(:data:`GROUNDED_BY`).

* with an LLM, ReAct style: the model sees the skill library (names, typed parameters,
  descriptions), the instruction (text and plan step), the facts and earlier observations; it
  reasons, calls ``run_skill(skill, args)`` (the observation is the skill's result: success, text,
  error code, facts delta), and ends the step with ``step_done(summary)`` or ``step_failed(reason)``;
* without one, :class:`DeterministicMapper`: exact / alias / normalised name match, a small synonym
  table of intents, arguments matched to world objects case-insensitively and to skill parameters
  by type and order, with state-aware choices (the held block is the one to place; pick before
  place when the hand is empty) and bounded repairs (walk to a place the agent is not near, open a
  closed container). Execution therefore works with no LLM at all.

The agent does not know the world process: it gets a :class:`WorldView` (world name, skills,
objects and their kinds) and an async ``run_skill(skill, args) -> SkillResult`` from the caller.
Every step is recorded (:class:`StepRecord`): instruction, thoughts, skill calls with results,
status and, on failure, a stable error code.
"""

from __future__ import annotations

import itertools
import json
import logging
import re
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, field_validator

from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import CONTINUE, AgentLLM, Tool, Toolbox, ToolResult, Transcript, converse
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMBackend, LLMResponse, Message
from tapas_mcp.vocab import normalise, tokens
from tapas_mcp.world.models import SkillInfo, SkillResult, WorldState

__all__ = [
    "GROUNDED_BY",
    "STEP_ERROR_CODES",
    "ActionExecutor",
    "DeterministicMapper",
    "RunSkill",
    "RunSkillArgs",
    "SkillCall",
    "StepDone",
    "StepFailed",
    "StepRecord",
    "WorldView",
    "match_object",
]

log = logging.getLogger("tapas_mcp.agents.executor")

RunSkill = Callable[[str, dict[str, Any]], Awaitable[SkillResult]]

#: step-level failure codes (besides the skills' own codes from ``world.models.ERROR_CODES``)
STEP_ERROR_CODES: dict[str, str] = {
    "unmappable_step": "no skill (or no arguments) could be found for the instruction",
    "turn_limit": "the executor used its turns for the step without finishing it",
    "step_failed": "the executor gave the step up (its reason is in `reason`)",
    "llm_error": "the executor's LLM failed (the step was then mapped deterministically)",
    "effect_not_observed": "the skills ran but the step's effect is not among the world facts (e.g. not heated)",
}

#: which path grounded a step (``StepRecord.grounded_by``)
GROUNDED_BY: dict[str, str] = {
    "deterministic": "the deterministic mapper grounded the step and its skills did it (no LLM call)",
    "llm": "the mapper could not ground the step unambiguously: the LLM executor (ReAct) did",
    "llm_recovery": "the mapper grounded the step, a skill failed: the LLM executor (ReAct) took over",
    "deterministic_fallback": "the LLM executor failed (an LLM error): the mapper grounded the step",
}
GroundedBy = Literal["deterministic", "llm", "llm_recovery", "deterministic_fallback"]

#: names that exist in a world without being objects of its state list
_FIXED_NAMES: dict[str, dict[str, str]] = {
    "tabletop": {"table": "table"},
    "kitchen": {"table": "surface", "counter": "surface"},
}
#: parameter types that accept more than one object kind
_TYPE_ACCEPTS: dict[str, set[str]] = {
    "support": {"block", "table"},
    "place": {"container", "surface"},
}
_TYPE_NAMES: dict[str, set[str]] = {"appliance": {"microwave"}}
_HOLDABLE = {"block", "item"}
_FILLER_TOKENS = {"block", "blocks", "obj", "object", "the", "a", "an", "item", "cube", "box", "thing"}


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SkillCall(_M):
    """One skill the executor ran, and what the world answered."""

    skill: str
    args: dict[str, Any] = Field(default_factory=dict)
    success: bool
    error: str | None = None
    observation: str = ""
    added: list[str] = Field(default_factory=list)
    removed: list[str] = Field(default_factory=list)
    side_effects: list[str] = Field(default_factory=list, description="objects that moved as a side effect")
    sim_steps: int = 0
    wall_s: float = 0.0

    @classmethod
    def of(cls, res: SkillResult) -> SkillCall:
        return cls(skill=res.skill, args=dict(res.args), success=res.success, error=res.error,
                   observation=res.observation, added=list(res.added), removed=list(res.removed),
                   side_effects=[s.object for s in res.side_effects], sim_steps=res.metrics.sim_steps,
                   wall_s=res.metrics.wall_s)


class StepRecord(_M):
    """The log of one plan step."""

    index: int = Field(description="position in the plan being executed (0-based)")
    plan: int = Field(default=0, description="0 = the original plan, k = the plan of the k-th re-planning")
    attempt: int = Field(default=1, description="validator round (1 = first execution)")
    instruction: str
    step: str = Field(description="the plan step, e.g. stack(red, green)")
    grounded_by: GroundedBy = Field(default="deterministic", description="which path grounded the step (GROUNDED_BY)")
    grounding: str = Field(default="", description="why: the mapper's grounding, or why the LLM was asked")
    llm_calls: int = Field(default=0, description="LLM executor calls for this step")
    thoughts: list[str] = Field(default_factory=list, description="the LLM's reasoning text per turn, or the mapper's choices")
    calls: list[SkillCall] = Field(default_factory=list)
    status: Literal["done", "failed"] = "done"
    summary: str = ""
    error: str | None = Field(default=None, description="a skill error code (not_clear, ...) or a STEP_ERROR_CODES key")
    reason: str | None = None
    turns: int = 0


# ------------------------------------------------------------------------------------ world view


@dataclass
class WorldView:
    """What the executor knows of the world: its skills and its named things with their kinds."""

    world: str
    skills: list[SkillInfo]
    kinds: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, world: str, skills: Iterable[SkillInfo], state: WorldState | None = None) -> WorldView:
        kinds = dict(_FIXED_NAMES.get(world, {}))
        if state is not None:
            for o in state.objects:
                if o.kind != "agent":
                    kinds[o.name] = o.kind
        return cls(world=world, skills=list(skills), kinds=kinds)

    def skill(self, name: str) -> SkillInfo | None:
        """The skill of that name, else the one whose name is the same under :func:`tapas_mcp.vocab.normalise`."""
        return next((s for s in self.skills if s.name == name), None) or next(
            (s for s in self.skills if normalise(s.name) == normalise(name)), None)

    def names(self) -> list[str]:
        return sorted(self.kinds)

    def accepts(self, typ: str, name: str) -> bool:
        kind = self.kinds.get(name)
        if kind is None:
            return False
        if typ == "location":
            return True
        if typ in _TYPE_NAMES:
            return name in _TYPE_NAMES[typ]
        return kind == typ or kind in _TYPE_ACCEPTS.get(typ, set())

    def of_type(self, typ: str) -> list[str]:
        return [n for n in self.names() if self.accepts(typ, n)]

    def library_text(self) -> str:
        """The skill library as the executor's LLM reads it."""
        lines = []
        for s in self.skills:
            params = ", ".join(f"{p.name}: {p.type}" + ("?" if p.optional else "") for p in s.parameters)
            alias = f" (variant of {s.alias_of})" if s.alias_of else ""
            lines.append(f"- {s.name}({params}){alias}: {s.description}")
            if s.preconditions:
                lines.append(f"    needs: {', '.join(s.preconditions)}")
        objs = ", ".join(f"{n} ({k})" for n, k in sorted(self.kinds.items()))
        return "\n".join(lines) + f"\nObjects: {objs}"


def match_object(arg: Any, names: Iterable[str]) -> str | None:
    """The world object a plan argument names, or None.

    Case-insensitive; ``blue_block`` / ``block-blue`` / ``Blue Block`` -> ``blue``;
    ``fridge_305`` -> ``fridge``; ``kitchentable`` -> ``table`` (a world name contained in the
    argument, longest first). Internal arguments (``h0``, ``pos-0-1``) map to nothing.
    """
    names = list(names)
    if not isinstance(arg, str) or not arg.strip():
        return None
    v = normalise(arg)
    by_norm = {normalise(n): n for n in names}
    if v in by_norm:
        return by_norm[v]
    toks = [t for t in tokens(arg) if t not in _FILLER_TOKENS and not t.isdigit()]
    joined = "".join(toks)
    if joined in by_norm:
        return by_norm[joined]
    hits = [n for n in names if normalise(n) in toks]
    if len(hits) == 1:
        return hits[0]
    contained = sorted((n for n in names if len(normalise(n)) >= 3 and normalise(n) in v), key=lambda n: -len(n))
    if contained and (len(contained) == 1 or len(contained[0]) > len(contained[1])):
        return contained[0]
    return None


def _fact_args(facts: Iterable[str], pred: str) -> list[list[str]]:
    out = []
    for f in facts:
        parts = f.strip("() ").split()
        if parts and parts[0] == pred:
            out.append(parts[1:])
    return out


# ------------------------------------------------------------------------------------ deterministic mapper

#: intent -> verbs (action-name tokens) that express it
_INTENT_WORDS: dict[str, set[str]] = {
    "pick": {"pick", "pickup", "grab", "grasp", "take", "lift", "unstack", "get", "fetch", "collect", "remove", "hold"},
    "place": {"place", "put", "putdown", "stack", "drop", "set", "release", "lower", "deposit", "onto", "putblockonto"},
    "move": {"move", "transfer", "relocate", "shift", "carry", "bring"},
    "walk": {"walk", "go", "goto", "navigate", "approach", "travel", "visit"},
    "open": {"open"},
    "close": {"close", "shut"},
    "switch_on": {"switchon", "turnon", "start", "activate", "poweron", "on"},
    "switch_off": {"switchoff", "turnoff", "stop", "deactivate", "poweroff", "off"},
    "wait": {"wait", "idle", "pause", "sleep"},
    "heat": {"heat", "warm", "cook", "microwave"},
    "insert": {"insert", "in", "into", "inside", "store", "load"},
    "home": {"home", "reset", "retract"},
}


def _intent(action: str, text: str = "") -> str | None:
    toks = tokens(action)
    joined = "".join(toks)
    pairs = {a + b for a, b in itertools.pairwise(toks)}
    words = set(toks) | pairs | {joined}
    for key in ("switch_on", "switch_off"):
        if words & _INTENT_WORDS[key] - {"on", "off"}:
            return key
        if ("switch" in toks or "turn" in toks) and (("on" in toks) == (key == "switch_on")):
            return key
    if words & _INTENT_WORDS["heat"]:
        return "heat"
    for key in ("walk", "open", "close", "wait", "home"):
        if words & _INTENT_WORDS[key]:
            return key
    if words & {"insert", "store", "load"} or (
            words & _INTENT_WORDS["insert"] and words & (_INTENT_WORDS["place"] | _INTENT_WORDS["move"])):
        return "insert"
    for key in ("move", "place", "pick"):
        if words & _INTENT_WORDS[key]:
            return key
    if text and toks != tokens(text)[: len(toks)]:
        first = tokens(text)[:2]
        if first:
            return _intent("_".join(first))
    return None


@dataclass
class _Plan:
    calls: list[tuple[str, dict[str, Any]]]
    note: str
    ambiguous: str | None = None  # why the grounding is a guess (then an LLM, if any, grounds the step)
    expect: list[str] = field(default_factory=list)  # facts the step must leave (checked after its skills)


#: argument names that stand for the robot itself (no skill argument)
_SELF_NAMES = {"agent", "robot", "me", "self", "hand", "arm", "gripper", "person", "character", "human"}


class DeterministicMapper:
    """Maps a plan step to skill calls without an LLM (see the module docstring)."""

    def __init__(self, view: WorldView) -> None:
        self.view = view

    # -- arguments
    def objects(self, args: Iterable[Any], text: str = "") -> tuple[list[str], list[float]]:
        """World objects named by the step's arguments (in order), and its numeric arguments.
        Falls back to world names mentioned in the instruction text when no argument maps."""
        names = self.view.names()
        objs, nums = [], []
        for a in args:
            m = match_object(a, names)
            if m is not None:
                objs.append(m)
                continue
            try:
                nums.append(float(a))
            except (TypeError, ValueError):
                pass
        if not objs and text:
            words = re.findall(r"[A-Za-z][A-Za-z0-9_\-]*", text)
            for w in words:
                m = match_object(w, names)
                if m is not None and m not in objs:
                    objs.append(m)
        return objs, nums

    def bind(self, skill: SkillInfo, objs: list[str], nums: list[float]) -> dict[str, Any] | None:
        """Fill ``skill``'s parameters from ``objs`` by type, in order; a required parameter with no
        argument takes the only object of its type, if there is exactly one. None when it cannot."""
        out: dict[str, Any] = {}
        pool = list(objs)
        nums = list(nums)
        for p in skill.parameters:
            if p.type == "number":
                if nums:
                    out[p.name] = nums.pop(0)
                elif not p.optional:
                    return None
                continue
            pick = next((o for o in pool if self.view.accepts(p.type, o)), None)
            if pick is not None:
                pool.remove(pick)
                out[p.name] = pick
                continue
            only = self.view.of_type(p.type)
            if p.optional:
                continue
            if len(only) == 1 and not objs:  # never replace a named object by another one
                out[p.name] = only[0]
                continue
            return None
        return out

    # -- mapping
    def unmapped(self, args: Iterable[Any], internal: Iterable[str] = ()) -> list[str]:
        """Step arguments that name nothing in the world (not a number, not internal, not the robot)."""
        names, skip = self.view.names(), set(map(str, internal))
        out = []
        for a in args:
            a = str(a)
            if a in skip or match_object(a, names) is not None or set(tokens(a)) & _SELF_NAMES:
                continue
            try:
                float(a)
            except ValueError:
                out.append(a)
        return out

    def map(self, action: str, args: list[Any], text: str, facts: list[str],
            internal: Iterable[str] = ()) -> _Plan | None:
        """Skill calls for one plan step in the current state, or None when none fits. A plan whose
        grounding is a guess says why in ``ambiguous`` (arguments that name nothing in the world,
        objects or the intent read from the instruction text only, a choice the state does not settle)."""
        plan = self._map(action, args, text, facts)
        if plan is not None and plan.ambiguous is None:
            unknown = self.unmapped(args, internal)
            if unknown:
                plan.ambiguous = f"argument(s) {', '.join(unknown)} name no object of the world"
        return plan

    def _map(self, action: str, args: list[Any], text: str, facts: list[str]) -> _Plan | None:
        v = self.view
        objs, nums = self.objects(args, text)
        from_text = bool(objs) and not any(match_object(a, v.names()) for a in args)
        guess = "the objects were read from the instruction text" if from_text else None
        exact = v.skill(action)
        if exact is not None:
            bound = self.bind(exact, objs, nums)
            if bound is not None:
                bound = self._order(exact.name, bound, facts)
                first = self._before(exact.name, bound, facts)
                return _Plan(first + [(exact.name, bound)], f"{action} is the skill {exact.name}", guess)
        intent = _intent(action)
        if intent is None:
            intent = _intent(action, text)
            if intent is None:
                return None
            guess = guess or f"the action name {action!r} names no skill intent (read from the text)"
        held = [a[0] for a in _fact_args(facts, "holding")]
        holdable = [o for o in objs if v.kinds.get(o) in _HOLDABLE]
        pick_skill = "pick" if v.skill("pick") else ("grab" if v.skill("grab") else None)
        if intent == "pick" and pick_skill:
            target = next((o for o in holdable if f"(clear {o})" in facts), holdable[0] if holdable else None)
            if len(holdable) >= 2:  # unstack(a, b): the block on top
                stacked = [a for a, b in _fact_args(facts, "on") if a in holdable and b in holdable]
                if stacked:
                    target = stacked[0]
                else:
                    guess = guess or f"{action}: which of {', '.join(holdable)} to take is not settled by the state"
            if target is None:
                return None
            return _Plan([(pick_skill, self._first_param(pick_skill, target))], f"{action} -> {pick_skill}({target})",
                         guess)
        if intent in ("place", "move", "insert"):
            if intent in ("move",) and not holdable and v.skill("walk_to") and objs:
                return _Plan([("walk_to", {"target": objs[-1]})], f"{action} -> walk_to({objs[-1]})", guess)
            item = next((h for h in held if h in objs), None) or (holdable[0] if holdable else (held[0] if held else None))
            if item is None:
                return None
            dests = [o for o in objs if o != item]
            if intent == "insert":
                dests = [o for o in dests if v.kinds.get(o) == "container"] or dests
            dest = dests[-1] if dests else ("table" if "table" in v.kinds and v.world == "tabletop" else None)
            if dest is None:
                return None
            if len(dests) > 1 and not all(self._is_at(item, d, facts) for d in dests[:-1]):
                guess = guess or (f"{action}: the destination of {item} among {', '.join(dests)} is not settled "
                                  "by the state")
            place = self._place_skill(dest)
            if place is None:
                return None
            calls: list[tuple[str, dict[str, Any]]] = []
            note = f"{action} -> {place[0]}({item}, {dest})"
            if item not in held and pick_skill:
                calls.append((pick_skill, self._first_param(pick_skill, item)))
                note = f"{action} -> {pick_skill}({item}) then {place[0]}({item}, {dest})"
            calls.append((place[0], {place[1]: item, place[2]: dest}))
            return _Plan(calls, note, guess)
        if intent == "walk" and v.skill("walk_to") and objs:
            if len(objs) > 2:
                guess = guess or f"{action}: where to walk among {', '.join(objs)} is not settled"
            return _Plan([("walk_to", {"target": objs[-1]})], f"{action} -> walk_to({objs[-1]})", guess)
        if intent == "heat" and v.skill("wait"):
            mw = next((o for o in objs if v.accepts("appliance", o)), None) or next(iter(v.of_type("appliance")), None)
            calls = []
            if mw and f"(is_on {mw})" not in facts and v.skill("switch_on"):
                calls.append(("switch_on", {"appliance": mw}))
            calls.append(("wait", {"seconds": nums[0] if nums else 5.0}))
            items = [o for o in objs if v.kinds.get(o) in _HOLDABLE]
            return _Plan(calls, f"{action} -> " + ", ".join(c[0] for c in calls), guess,
                         expect=[f"(heated {i})" for i in items])
        skill_name = {"open": "open", "close": "close", "switch_on": "switch_on", "switch_off": "switch_off",
                      "wait": "wait", "home": "home"}.get(intent)
        sk = v.skill(skill_name) if skill_name else None
        if sk is None:
            return None
        bound = self.bind(sk, objs, nums)
        if bound is None:
            return None
        return _Plan(self._before(sk.name, bound, facts) + [(sk.name, bound)], f"{action} -> {sk.name}({bound})", guess)

    @staticmethod
    def _is_at(item: str, place: str, facts: list[str]) -> bool:
        """The item is on / inside ``place`` now, or in the hand (the 'from' argument of a move)."""
        return (f"(on {item} {place})" in facts or f"(inside {item} {place})" in facts or f"(holding {item})" in facts
                or (place == "table" and f"(on-table {item})" in facts))

    @staticmethod
    def _order(skill: str, bound: dict[str, Any], facts: list[str]) -> dict[str, Any]:
        """A domain may order the two blocks the other way round (``stack(under, top)``,
        ``unstack(below, top)``): the state tells which is which."""
        a, b = bound.get("block"), bound.get("on", bound.get("below"))
        if not (isinstance(a, str) and isinstance(b, str)) or b == "table":
            return bound
        key = "on" if "on" in bound else "below"
        if skill == "unstack" and f"(on {a} {b})" not in facts and f"(on {b} {a})" in facts:
            return {"block": b, key: a}
        if skill in ("stack", "place") and f"(holding {a})" not in facts and f"(holding {b})" in facts:
            return {"block": b, key: a}
        return bound

    def _first_param(self, skill: str, value: str) -> dict[str, Any]:
        sk = self.view.skill(skill)
        return {sk.parameters[0].name: value} if sk and sk.parameters else {}

    def _place_skill(self, dest: str) -> tuple[str, str, str] | None:
        """(skill, item param, destination param) for putting something on/into ``dest``."""
        v = self.view
        kind = v.kinds.get(dest)
        if v.skill("place"):
            return ("place", "block", "on")
        if kind == "container" and v.skill("put_in"):
            return ("put_in", "item", "container")
        if kind == "surface" and v.skill("put_on"):
            return ("put_on", "item", "surface")
        return None

    def _before(self, skill: str, bound: dict[str, Any], facts: list[str]) -> list[tuple[str, dict[str, Any]]]:
        """Picking up before placing when a 'place' skill finds the hand empty but the block clear."""
        if skill in ("place", "stack", "put_down") and self.view.skill("pick"):
            b = bound.get("block")
            if b and f"(holding {b})" not in facts and "(handempty)" in facts and f"(clear {b})" in facts:
                return [("pick", {"block": b})]
        return []

    def repair(self, failed: SkillResult, facts: list[str]) -> list[tuple[str, dict[str, Any]]]:
        """Calls that may remove the cause of a failure (then the failed call is retried)."""
        v = self.view
        args = failed.args or {}
        named = [str(a) for a in args.values() if isinstance(a, str) and a in v.kinds]
        places = [a for a in named if v.kinds.get(a) not in _HOLDABLE]
        target = places[-1] if places else (named[0] if named else None)
        if failed.error == "not_near" and v.skill("walk_to"):
            place = target
            if not places and target:  # an item: go where it is
                inside = [c for i, c in _fact_args(facts, "inside") if i == target]
                on = [s for i, s in _fact_args(facts, "on") if i == target]
                place = (inside or on or [target])[0]
            if place:
                return [("walk_to", {"target": place})]
        if failed.error == "container_closed" and v.skill("open"):
            cont = next((str(a) for a in args.values() if v.kinds.get(str(a)) == "container"), None)
            if cont is None and target:
                cont = next((c for i, c in _fact_args(facts, "inside") if i == target), None)
            if cont:
                pre = [] if f"(near {cont})" in facts or not v.skill("walk_to") else [("walk_to", {"target": cont})]
                return pre + [("open", {"container": cont})]
        return []


# ------------------------------------------------------------------------------------ the agent

class RunSkillArgs(BaseModel):
    """Run one skill of the robot in the world; returns the observation (success, what happened, an
    error code when it failed, facts that changed)."""

    skill: str = Field(description="a skill name from the library")
    args: Annotated[dict[str, Any] | list[Any], WithJsonSchema({  # a list: by position (mapped in the handler)
        "type": "object", "description": 'arguments by parameter name, e.g. {"block": "red"}'})] = Field(
        default_factory=dict)

    @field_validator("args", mode="before")
    @classmethod
    def _json_text(cls, v: Any) -> Any:  # some models send the arguments object as JSON text
        if isinstance(v, str):
            v = json.loads(v) if v.strip() else None
        return v or {}


class StepDone(BaseModel):
    """The instruction is carried out: end this step."""

    model_config = ConfigDict(json_schema_extra={"required": ["summary"]})  # asked for; a call without it still ends
    summary: str = ""


class StepFailed(BaseModel):
    """The instruction cannot be carried out with the available skills: end this step as failed."""

    model_config = ConfigDict(json_schema_extra={"required": ["reason"]})
    reason: str = ""


def _observation(res: SkillResult) -> str:
    data = {"success": res.success, "observation": res.observation, "error": res.error, "hint": res.hint,
            "added": res.added, "removed": res.removed,
            "side_effects": [s.object for s in res.side_effects], "facts": res.facts}
    return json.dumps({k: v for k, v in data.items() if v not in (None, [], "")})


class ActionExecutor:
    """Executes translated plan steps in one world (agent name ``executor``)."""

    agent = "executor"

    def __init__(self, view: WorldView, run_skill: RunSkill, *, backend: LLMBackend | None = None,
                 max_turns: int = 6, max_tokens: int | None = None, workspace: str | None = None) -> None:
        self.view = view
        self.run_skill = run_skill
        self.max_turns = max(1, int(max_turns))
        self.llm = AgentLLM(backend, self.agent, workspace, max_tokens) if backend is not None else None
        self.mapper = DeterministicMapper(view)
        self.observations: list[str] = []  # short history across steps (latest last)
        self._last_facts: list[str] = []

    async def execute_step(self, index: int, action: str, args: list[str], text: str, facts: list[str], *,
                           feedback: str | None = None, plan: int = 0, attempt: int = 1,
                           internal: Iterable[str] = ()) -> StepRecord:
        """Run one instruction. Deterministic first: the mapper grounds the step; the LLM (ReAct) is
        asked only when the grounding is a guess (``_Plan.ambiguous``) or a skill of the mapped
        sequence fails (after the mapper's bounded repairs). ``internal``: arguments the translation
        marked as internal (heights, counters), which need not name a world object."""
        step = f"{action}({', '.join(map(str, args))})"
        rec = StepRecord(index=index, plan=plan, attempt=attempt, instruction=text, step=step)
        mapped = self.mapper.map(action, args, text, facts, internal)
        if self.llm is None or (mapped is not None and mapped.ambiguous is None):
            await self._deterministic(rec, action, args, text, facts, mapped)
            if self.llm is not None and rec.status == "failed":
                tried = self._tried(rec)
                rec.thoughts.append(f"(the mapped skills failed: {rec.error}; the LLM executor takes over)")
                rec.grounded_by, rec.grounding = "llm_recovery", f"{rec.grounding}; failed: {rec.error}: {rec.reason}"
                await self._react_guarded(rec, action, args, text, self._last_facts or facts, feedback, tried)
        else:
            rec.grounded_by = "llm"
            rec.grounding = mapped.ambiguous if mapped is not None else "the mapper found no skill for the step"
            await self._react_guarded(rec, action, args, text, facts, feedback, None)
        self.observations.append(f"step {index + 1} {step}: {rec.status}"
                                 + (f" ({rec.error}: {rec.reason})" if rec.status == "failed" else ""))
        del self.observations[:-8]
        return rec

    @staticmethod
    def _tried(rec: StepRecord) -> tuple[str, str, str]:
        """What the mapper did before the LLM took over: its grounding, the calls it ran, the failure."""
        calls = "; ".join(f"{c.skill}({', '.join(f'{k}={v}' for k, v in c.args.items())}) -> "
                          + ("ok" if c.success else f"FAILED {c.error}: {c.observation[:200]}") for c in rec.calls)
        return rec.summary or rec.grounding, calls, f"{rec.error}: {rec.reason}"

    async def _react_guarded(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                             feedback: str | None, tried: tuple[str, str, str] | None) -> None:
        """The ReAct loop; on an LLM failure the mapper grounds the step (when it has not tried yet)."""
        rec.status, rec.error, rec.reason, rec.summary = "done", None, None, ""
        try:
            await self._react(rec, action, args, text, facts, feedback, tried)
        except TapasError as exc:  # an LLM failure: map deterministically, say so
            log.warning("executor LLM failed on step %s: %s", rec.index, exc)
            rec.thoughts.append(f"(the LLM failed: {exc.code}: {exc.message[:200]}; mapping deterministically)")
            if tried is not None:  # the mapper's skills already failed: the step fails with their error
                rec.status, rec.error = "failed", rec.calls[-1].error if rec.calls and rec.calls[-1].error else "llm_error"
                rec.reason = f"the mapped skills failed and the LLM executor failed ({exc.code})"
                return
            rec.grounded_by = "deterministic_fallback"
            await self._deterministic(rec, action, args, text, self._last_facts if rec.calls else facts)
            if rec.status == "done":
                rec.summary += " (after an LLM error)"

    async def _call(self, rec: StepRecord, skill: str, args: dict[str, Any]) -> SkillResult:
        res = await self.run_skill(skill, args)
        rec.calls.append(SkillCall.of(res))
        self._last_facts = list(res.facts)
        return res

    async def _deterministic(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                             plan: _Plan | None = None) -> None:
        plan = plan or self.mapper.map(action, args, text, facts)
        if plan is None:
            rec.status, rec.error = "failed", "unmappable_step"
            rec.reason = (f"no skill matches {rec.step!r} ({text!r}); skills: "
                          + ", ".join(s.name for s in self.view.skills) + "; objects: " + ", ".join(self.view.names()))
            return
        rec.thoughts.append(f"mapped: {plan.note}" + (f" (a guess: {plan.ambiguous})" if plan.ambiguous else ""))
        rec.grounding = rec.grounding or plan.note
        current = list(facts)
        budget = self.max_turns
        for skill, bound in plan.calls:
            res = None
            for tries in range(3):  # the call, and again after each of up to two repairs (chained causes)
                if budget <= 0:
                    rec.status, rec.error = "failed", "turn_limit"
                    rec.reason = f"{self.max_turns} skill calls did not complete the step"
                    return
                budget -= 1
                res = await self._call(rec, skill, bound)
                current = list(res.facts) or current
                rec.turns += 1
                if res.success:
                    break
                fix = self.mapper.repair(res, current) if tries < 2 else []
                if not fix or budget < len(fix) + 1:
                    break
                rec.thoughts.append(f"{skill} failed ({res.error}); repair: " + ", ".join(f"{s}({a})" for s, a in fix))
                ok = True
                for fs, fa in fix:
                    budget -= 1
                    r2 = await self._call(rec, fs, fa)
                    current = list(r2.facts) or current
                    if not r2.success:
                        ok = False
                        break
                if not ok:
                    break
            assert res is not None
            if not res.success:
                rec.status, rec.error = "failed", res.error or "step_failed"
                rec.reason = f"{skill}({', '.join(f'{k}={v}' for k, v in bound.items())}): {res.observation}"
                return
        missing = [f for f in plan.expect if f not in current]
        if missing:
            rec.status, rec.error = "failed", "effect_not_observed"
            rec.reason = f"{plan.note}: the skills ran but {', '.join(missing)} does not hold"
            return
        rec.status = "done"
        rec.summary = plan.note

    async def _react(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                     feedback: str | None, tried: tuple[str, str, str] | None = None) -> None:
        assert self.llm is not None
        mapped, ran, failed = tried or ("", "", "")
        user = render("executor.user", NUMBER=rec.index + 1, TEXT=text, STEP=rec.step, WORLD=self.view.world,
                      LIBRARY=self.view.library_text(), FACTS=" ".join(facts) or "(none)",
                      EARLIER="\n".join(f"- {o}" for o in self.observations), MAPPED=mapped, RAN=ran, FAILED=failed,
                      FEEDBACK=feedback)
        transcript = Transcript(messages=[Message.user(user)])
        nudged = ended = False

        async def go_on(nudge: bool = False) -> Any:
            """After each turn; with ``nudge`` after a reply without a tool call (nudged once, then given
            up): the turn limit (``max_turns`` LLM calls) fails the step."""
            nonlocal nudged
            if (nudge and nudged) or sum(m.role == "assistant" for m in transcript.messages) >= self.max_turns:
                rec.status, rec.error = "failed", "turn_limit"
                rec.reason = f"no step_done / step_failed within {self.max_turns} turns"
                return None
            if nudge:
                nudged = True
                transcript.messages.append(Message.user(render("executor.nudge")))
            return CONTINUE

        try:
            await converse(self.llm, Message.system(system_prompt("executor")), transcript,
                           Toolbox.of(self._tools(rec)), on_reply=lambda _: go_on(nudge=True), after_tools=go_on)
            ended = True
        finally:  # the LLM's part of the record: its calls (one that failed or was cancelled too), its reasoning
            replies = [m for m in transcript.messages if m.role == "assistant"]
            rec.llm_calls = rec.turns = len(replies) + (0 if ended or transcript.pending else 1)
            rec.thoughts += [m.content.strip()[:2000] for m in replies if m.content.strip()]

    def _tools(self, rec: StepRecord) -> list[Tool]:
        """run_skill, step_done and step_failed for the step ``rec`` (the two last end the loop)."""

        async def run(a: RunSkillArgs) -> ToolResult:
            sargs = a.args
            if isinstance(sargs, list):  # by position: the skill's parameters in order
                sk = self.view.skill(a.skill)
                sargs = {p.name: v for p, v in zip(sk.parameters, sargs)} if sk else {"_": sargs}
            res = await self._call(rec, a.skill, dict(sargs))
            return ToolResult(_observation(res), is_error=not res.success)

        async def done(a: StepDone) -> ToolResult:
            last = rec.calls[-1] if rec.calls else None
            if last is not None and not last.success:
                rec.status, rec.error = "failed", last.error or "step_failed"
                rec.reason = f"step_done was called but the last skill failed: {last.skill}: {last.observation}"
            else:
                rec.status, rec.summary = "done", a.summary[:500]
            return ToolResult("the step ended", stop=True)

        async def failed(a: StepFailed) -> ToolResult:
            rec.status, rec.error = "failed", (rec.calls[-1].error if rec.calls and rec.calls[-1].error
                                               else "step_failed")
            rec.reason = (a.reason or "the executor gave up")[:500]
            return ToolResult("the step ended", stop=True)

        return [Tool("run_skill", RunSkillArgs, run), Tool("step_done", StepDone, done),
                Tool("step_failed", StepFailed, failed)]
