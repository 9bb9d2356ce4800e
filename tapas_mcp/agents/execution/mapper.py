"""The deterministic mapper: a plan step grounded on the world's skills without an LLM.

Exact / alias / normalised name match, a small synonym table of intents, arguments matched to world
objects case-insensitively and to skill parameters by type and order, with state-aware choices (the
held block is the one to place; pick before place when the hand is empty) and bounded repairs (walk
to a place the agent is not near, open a closed container). A grounding that would be a guess says
why (:attr:`StepPlan.ambiguous`); the executor then asks its LLM, if it has one.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from tapas_mcp.agents.execution.view import HOLDABLE, WorldView, fact_args, match_object
from tapas_mcp.vocab import tokens
from tapas_mcp.world.models import SkillInfo, SkillResult

__all__ = ["DeterministicMapper", "StepPlan"]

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
class StepPlan:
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
            internal: Iterable[str] = ()) -> StepPlan | None:
        """Skill calls for one plan step in the current state, or None when none fits. A plan whose
        grounding is a guess says why in ``ambiguous`` (arguments that name nothing in the world,
        objects or the intent read from the instruction text only, a choice the state does not settle)."""
        plan = self._map(action, args, text, facts)
        if plan is not None and plan.ambiguous is None:
            unknown = self.unmapped(args, internal)
            if unknown:
                plan.ambiguous = f"argument(s) {', '.join(unknown)} name no object of the world"
        return plan

    def _map(self, action: str, args: list[Any], text: str, facts: list[str]) -> StepPlan | None:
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
                return StepPlan(first + [(exact.name, bound)], f"{action} is the skill {exact.name}", guess)
        intent = _intent(action)
        if intent is None:
            intent = _intent(action, text)
            if intent is None:
                return None
            guess = guess or f"the action name {action!r} names no skill intent (read from the text)"
        held = [a[0] for a in fact_args(facts, "holding")]
        holdable = [o for o in objs if v.kinds.get(o) in HOLDABLE]
        pick_skill = "pick" if v.skill("pick") else ("grab" if v.skill("grab") else None)
        if intent == "pick" and pick_skill:
            target = next((o for o in holdable if f"(clear {o})" in facts), holdable[0] if holdable else None)
            if len(holdable) >= 2:  # unstack(a, b): the block on top
                stacked = [a for a, b in fact_args(facts, "on") if a in holdable and b in holdable]
                if stacked:
                    target = stacked[0]
                else:
                    guess = guess or f"{action}: which of {', '.join(holdable)} to take is not settled by the state"
            if target is None:
                return None
            return StepPlan([(pick_skill, self._first_param(pick_skill, target))], f"{action} -> {pick_skill}({target})",
                         guess)
        if intent in ("place", "move", "insert"):
            if intent in ("move",) and not holdable and v.skill("walk_to") and objs:
                return StepPlan([("walk_to", {"target": objs[-1]})], f"{action} -> walk_to({objs[-1]})", guess)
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
            return StepPlan(calls, note, guess)
        if intent == "walk" and v.skill("walk_to") and objs:
            if len(objs) > 2:
                guess = guess or f"{action}: where to walk among {', '.join(objs)} is not settled"
            return StepPlan([("walk_to", {"target": objs[-1]})], f"{action} -> walk_to({objs[-1]})", guess)
        if intent == "heat" and v.skill("wait"):
            mw = next((o for o in objs if v.accepts("appliance", o)), None) or next(iter(v.of_type("appliance")), None)
            calls = []
            if mw and f"(is_on {mw})" not in facts and v.skill("switch_on"):
                calls.append(("switch_on", {"appliance": mw}))
            calls.append(("wait", {"seconds": nums[0] if nums else 5.0}))
            items = [o for o in objs if v.kinds.get(o) in HOLDABLE]
            return StepPlan(calls, f"{action} -> " + ", ".join(c[0] for c in calls), guess,
                         expect=[f"(heated {i})" for i in items])
        skill_name = {"open": "open", "close": "close", "switch_on": "switch_on", "switch_off": "switch_off",
                      "wait": "wait", "home": "home"}.get(intent)
        sk = v.skill(skill_name) if skill_name else None
        if sk is None:
            return None
        bound = self.bind(sk, objs, nums)
        if bound is None:
            return None
        return StepPlan(self._before(sk.name, bound, facts) + [(sk.name, bound)], f"{action} -> {sk.name}({bound})", guess)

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
        places = [a for a in named if v.kinds.get(a) not in HOLDABLE]
        target = places[-1] if places else (named[0] if named else None)
        if failed.error == "not_near" and v.skill("walk_to"):
            place = target
            if not places and target:  # an item: go where it is
                inside = [c for i, c in fact_args(facts, "inside") if i == target]
                on = [s for i, s in fact_args(facts, "on") if i == target]
                place = (inside or on or [target])[0]
            if place:
                return [("walk_to", {"target": place})]
        if failed.error == "container_closed" and v.skill("open"):
            cont = next((str(a) for a in args.values() if v.kinds.get(str(a)) == "container"), None)
            if cont is None and target:
                cont = next((c for i, c in fact_args(facts, "inside") if i == target), None)
            if cont:
                pre = [] if f"(near {cont})" in facts or not v.skill("walk_to") else [("walk_to", {"target": cont})]
                return pre + [("open", {"container": cont})]
        return []
