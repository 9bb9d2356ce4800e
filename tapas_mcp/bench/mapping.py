"""Map a plan of a *generated* model onto the ground-truth PDDL domain, so it can be validated there.

Why: a generated domain names its actions, parameters and objects its own way (``pick_up(b1)``
for the ground truth's ``pickup b1``, ``move_up(robot1, tile_1-1, tile_0-1)`` for floortile's
``up``, a hoist argument moved to the end ...). The benchmark's verdict must come from the
ground-truth domain and problem (LLM+P validated with VAL against them), so the plan is renamed
first. The mapping is a *schema-level renaming*, never a per-step search:

* **actions**: names are compared normalised (case, ``-``/``_``/spaces). When no ground-truth
  action has the same normalised name, name tokens are compared (``fill_shot_glass`` contains
  ``fill-shot``'s tokens; ``to``/``from``/... are ignored), best Jaccard overlap first;
* **arguments**: for each generated action one assignment of its arguments to the ground-truth
  parameters, the same for every step: the permutations whose objects fit the ground-truth
  parameter types in *every* step that uses the action; identity preferred, then the fewest
  moved arguments. Extra generated arguments may be dropped (fewest first); a ground-truth
  parameter with no generated argument is filled only when exactly one object has its type;
* **objects**: generated object names are matched to the ground-truth problem's objects,
  case-insensitively, ``-`` = ``_``, then with separators removed when that is unambiguous.

Several mappings can fit (blocksworld ``stack(x, y)``: identity and swap both type-check); they
are returned best first, at most ``max_candidates``, and the caller validates them in that order
(a plan counts as valid when one of these few renamings is valid in the ground truth; the record
says which one and how many were tried). Where no mapping fits, the result says why and the
problem counts as failed ("unmappable"), never as passed.

Pure Python on plain data (:class:`GroundTruthInfo`); :func:`ground_truth_info` builds that from
the ground-truth PDDL with our reader.
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.results import PlanStep

__all__ = [
    "MAX_CANDIDATES",
    "ActionMapping",
    "GroundTruthInfo",
    "PlanMapping",
    "ground_truth_info",
    "map_plan",
    "name_tokens",
    "normalise_name",
]

MAX_CANDIDATES = 6
_STOP = frozenset({"to", "from", "the", "a", "an", "on", "onto", "in", "into", "at", "of", "with", "by", "for"})
_MAX_ASSIGNMENTS = 50_000


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class GroundTruthInfo(_M):
    """What the mapping needs from a ground-truth domain + problem (original PDDL names).

    ``actions``: action -> alternatives of parameter type lists (several when an ``either``
    parameter was expanded); ``objects``: object (constants included) -> type; ``parents``:
    type -> parent type (``None`` at the root).
    """

    actions: dict[str, list[list[str]]]
    objects: dict[str, str]
    parents: dict[str, str | None] = Field(default_factory=dict)

    def is_a(self, typ: str, of: str) -> bool:
        seen = set()
        t: str | None = typ
        while t is not None and t not in seen:
            if t == of:
                return True
            seen.add(t)
            t = self.parents.get(t)
        return of == "object"

    def fits(self, obj: str, typ: str) -> bool:
        return obj in self.objects and self.is_a(self.objects[obj], typ)


class ActionMapping(_M):
    """How one generated action maps: onto ``gt_action``; ``order[j]`` is the generated argument
    index for ground-truth parameter j, or ``None`` when filled with ``fill[j]``."""

    action: str
    gt_action: str
    order: list[int | None]
    fill: dict[int, str] = Field(default_factory=dict)
    name_match: str = Field(description="'exact' (normalised) or 'tokens'")


class PlanMapping(_M):
    """One candidate renaming of a plan (``ok``) or why none exists (``reason``)."""

    ok: bool
    steps: list[PlanStep] = Field(default_factory=list, description="the plan in ground-truth names")
    actions: dict[str, ActionMapping] = Field(default_factory=dict)
    objects: dict[str, str] = Field(default_factory=dict, description="generated object -> ground-truth object")
    reason: str | None = None

    def describe(self) -> dict[str, Any]:
        """Compact, JSON-ready: {generated action: 'gt(order)'} and the renamed objects."""
        acts = {}
        for a, m in self.actions.items():
            order = ",".join("*" if i is None else str(i) for i in m.order)
            acts[a] = f"{m.gt_action}({order})" + (" ~tokens" if m.name_match == "tokens" else "")
        return {"actions": acts, "objects": {k: v for k, v in self.objects.items() if k != v}}


# ------------------------------------------------------------------------------------ names


def normalise_name(name: str) -> str:
    """Case-folded, with ``-``, ``_`` and spaces removed: ``Pick_Up`` == ``pick-up`` == ``pickup``."""
    return re.sub(r"[\s_\-]+", "", name.strip().lower())


def name_tokens(name: str) -> frozenset[str]:
    """Word tokens of a name (camelCase and separators split, plural 's' dropped, stop words out)."""
    spaced = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", name.strip())
    words = [w for w in re.split(r"[^A-Za-z0-9]+", spaced.lower()) if w]
    out = set()
    for w in words:
        if w in _STOP:
            continue
        out.add(w[:-1] if len(w) > 3 and w.endswith("s") and not w.endswith("ss") else w)
    return frozenset(out)


def _gt_action_candidates(action: str, gt: GroundTruthInfo) -> list[tuple[str, str, float]]:
    """(gt action, 'exact'|'tokens', score) best first."""
    norm = normalise_name(action)
    exact = [g for g in gt.actions if normalise_name(g) == norm]
    if exact:
        return [(g, "exact", 1.0) for g in sorted(exact)]
    mine = name_tokens(action)
    found = []
    for g in gt.actions:
        theirs = name_tokens(g)
        if mine and theirs and (theirs <= mine or mine <= theirs):
            found.append((g, "tokens", len(mine & theirs) / len(mine | theirs)))
    return sorted(found, key=lambda t: (-t[2], t[0]))


def _object_map(names: set[str], gt: GroundTruthInfo) -> tuple[dict[str, str], list[str]]:
    """Generated object names -> ground-truth objects; the names that match none."""
    exact = {o.lower(): o for o in gt.objects}
    dashed: dict[str, list[str]] = {}
    stripped: dict[str, list[str]] = {}
    for o in gt.objects:
        dashed.setdefault(o.lower().replace("-", "_"), []).append(o)
        stripped.setdefault(normalise_name(o), []).append(o)
    out, missing = {}, []
    for n in sorted(names):
        low = n.lower()
        if low in exact:
            out[n] = exact[low]
        elif len(dashed.get(low.replace("-", "_"), [])) == 1:
            out[n] = dashed[low.replace("-", "_")][0]
        elif len(stripped.get(normalise_name(n), [])) == 1:
            out[n] = stripped[normalise_name(n)][0]
        else:
            missing.append(n)
    return out, missing


# ------------------------------------------------------------------------------------ arguments


def _assignments(m: int, n: int, allowed: list[set[int]] | None = None,
                 fillable: list[bool] | None = None) -> list[tuple[int | None, ...]]:
    """The injective assignments of ``m`` generated arguments to ``n`` ground-truth slots, best
    first (see :func:`_assignment_cost`). ``order[j]`` is the argument for slot j, or ``None`` (slot
    filled by a constant). ``allowed[j]``: the arguments that may go to slot j (type pruning);
    ``fillable[j]``: whether slot j may stay ``None``. Capped at ``_MAX_ASSIGNMENTS``."""
    allowed = allowed if allowed is not None else [set(range(m)) for _ in range(n)]
    fillable = fillable if fillable is not None else [True] * n
    out: list[tuple[int | None, ...]] = []
    order: list[int | None] = [None] * n
    used: set[int] = set()

    def rec(j: int) -> None:
        if len(out) >= _MAX_ASSIGNMENTS:
            return
        if j == n:
            out.append(tuple(order))
            return
        for i in sorted(allowed[j] - used):
            order[j] = i
            used.add(i)
            rec(j + 1)
            used.discard(i)
        if fillable[j]:
            order[j] = None
            rec(j + 1)
        order[j] = None

    rec(0)
    return sorted(out, key=_assignment_cost)


def _assignment_cost(order: tuple[int | None, ...]) -> tuple:
    """Fewest fills, then the generated arguments' relative order kept (fewest inversions: a robot
    argument moved from last to first keeps the two tiles in order), then fewest moved."""
    used = [x for x in order if x is not None]
    inversions = sum(1 for i in range(len(used)) for j in range(i + 1, len(used)) if used[i] > used[j])
    moved = sum(1 for j, x in enumerate(order) if x is not None and x != j)
    return (len(order) - len(used), -len(used), inversions, moved, tuple(-1 if x is None else x for x in order))


def _fits_alternative(gt: GroundTruthInfo, objs: list[str | None], types: list[str]) -> bool:
    return all(o is not None and gt.fits(o, t) for o, t in zip(objs, types))


def _unique_fill(gt: GroundTruthInfo, typ: str, cache: dict[str, str | None]) -> str | None:
    if typ not in cache:
        found = [o for o in gt.objects if gt.fits(o, typ)]
        cache[typ] = found[0] if len(found) == 1 else None
    return cache[typ]


def _action_options(action: str, uses: list[list[str]], gt: GroundTruthInfo,
                    objmap: dict[str, str], limit: int) -> tuple[list[ActionMapping], str]:
    """Consistent mappings of one generated action (best first) or why there are none."""
    cands = _gt_action_candidates(action, gt)
    if not cands:
        return [], f"no ground-truth action matches {action!r} (ground truth: {', '.join(sorted(gt.actions))})"
    arities = {len(a) for a in uses}
    if len(arities) != 1:
        return [], f"{action!r} is used with different numbers of arguments ({sorted(arities)})"
    m = arities.pop()
    uses = [list(u) for u in sorted({tuple(u) for u in uses})]
    fill_cache: dict[str, str | None] = {}
    options: list[ActionMapping] = []
    why = []
    for g, how, _score in cands:
        alts = gt.actions[g]
        found_for_g = 0
        for types in alts:
            n = len(types)
            same_n = [t for t in alts if len(t) == n]
            # type pruning: argument i may go to slot j only if it fits slot j's type (in some
            # alternative) in every step; slot j may stay empty only if one object has its type
            allowed = [{i for i in range(m) if all(any(gt.fits(objmap.get(u[i], ""), t[j]) for t in same_n)
                                                   for u in uses)} for j in range(n)]
            fillable = [_unique_fill(gt, types[j], fill_cache) is not None for j in range(n)]
            for order in _assignments(m, n, allowed, fillable):
                fills = {j: _unique_fill(gt, types[j], fill_cache) for j, x in enumerate(order) if x is None}
                good = True
                for args in uses:
                    objs = [fills[j] if x is None else objmap.get(args[x]) for j, x in enumerate(order)]
                    if not any(_fits_alternative(gt, objs, t) for t in alts if len(t) == n):
                        good = False
                        break
                if good:
                    mapping = ActionMapping(action=action, gt_action=g, order=list(order), fill=fills, name_match=how)
                    if mapping not in options:
                        options.append(mapping)
                        found_for_g += 1
                    if found_for_g >= limit:
                        break
            if found_for_g >= limit:
                break
        if not found_for_g:
            sig = " | ".join("(" + ", ".join(t) + ")" for t in alts)
            why.append(f"{g}{sig}")
    if not options:
        return [], (f"the arguments of {action!r} (arity {m}) fit no ground-truth signature in every step: "
                    + "; ".join(why))
    return options, ""


def _combos_by_rank(sizes: list[int], limit: int) -> list[tuple[int, ...]]:
    """Index tuples (one option per action) in order of increasing total rank, at most ``limit``."""
    out: list[tuple[int, ...]] = []

    def rec(i: int, left: int, acc: tuple[int, ...]) -> None:
        if len(out) >= limit:
            return
        if i == len(sizes):
            if left == 0:
                out.append(acc)
            return
        for r in range(min(left, sizes[i] - 1) + 1):
            rec(i + 1, left - r, acc + (r,))

    top = sum(s - 1 for s in sizes)
    for total in range(top + 1):
        rec(0, total, ())
        if len(out) >= limit:
            break
    return out[:limit]


def map_plan(steps: list[PlanStep], gt: GroundTruthInfo, *, max_candidates: int = MAX_CANDIDATES) -> list[PlanMapping]:
    """Candidate renamings of ``steps`` into ground-truth names, best first (at most
    ``max_candidates``). When none exists: one ``PlanMapping(ok=False, reason=...)``."""
    if not steps:
        return [PlanMapping(ok=True)]
    objmap, missing = _object_map({a for s in steps for a in s.args}, gt)
    if missing:
        shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
        return [PlanMapping(ok=False, objects=objmap,
                            reason=f"{len(missing)} plan object(s) match no ground-truth object: {shown}")]
    uses: dict[str, list[list[str]]] = {}
    for s in steps:
        uses.setdefault(s.action, []).append(list(s.args))
    per_action: dict[str, list[ActionMapping]] = {}
    for action, used in uses.items():
        options, why = _action_options(action, used, gt, objmap, max_candidates)
        if not options:
            return [PlanMapping(ok=False, objects=objmap, reason=why)]
        per_action[action] = options
    names = list(per_action)
    combos = _combos_by_rank([len(per_action[a]) for a in names], max_candidates)
    out = []
    for combo in combos:
        chosen = {a: per_action[a][i] for a, i in zip(names, combo)}
        mapped = []
        for s in steps:
            am = chosen[s.action]
            args = [am.fill[j] if x is None else objmap[s.args[x]] for j, x in enumerate(am.order)]
            mapped.append(PlanStep(index=s.index, action=am.gt_action, args=args))
        out.append(PlanMapping(ok=True, steps=mapped, actions=chosen, objects=objmap))
    return out


# ------------------------------------------------------------------------------------ ground truth


def ground_truth_info(domain_pddl: str, problem_pddl: str) -> GroundTruthInfo:
    """Signatures, objects and types of a ground-truth domain + problem, in original names.

    Parsed in this process with our reader and normaliser (trusted benchmark files only).
    """
    from tapas_mcp.planning.pddl_io import load_pddl, names_of

    problem = load_pddl(domain_pddl, problem_pddl).problem
    names = names_of(problem)
    actions: dict[str, list[list[str]]] = {}
    for a in problem.actions:
        actions.setdefault(names.action(a.name), []).append([p.type.name for p in a.parameters])
    objects = {names.obj(o.name): o.type.name for o in problem.all_objects}
    parents = {t.name: (t.father.name if t.father is not None else None) for t in problem.user_types}
    return GroundTruthInfo(actions=actions, objects=objects, parents=parents)
