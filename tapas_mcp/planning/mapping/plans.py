"""Map a plan of a *generated* model onto the ground-truth PDDL domain, so it can be validated there.

Why: a generated domain names its actions, parameters and objects its own way (``pick_up(b1)``
for the ground truth's ``pickup b1``, ``move_up(robot1, tile_1-1, tile_0-1)`` for floortile's
``up``, a hoist argument moved to the end ...). The verdict must come from the ground-truth domain
and problem, so the plan is renamed first. :func:`map_plan` is a *schema-level renaming*, never a
per-step search (that is :mod:`tapas_mcp.planning.mapping.steps`):

* **actions** by name (:mod:`tapas_mcp.planning.mapping.names`): normalised equal, else by words;
* **arguments**: for each generated action one assignment of its arguments to the ground-truth
  parameters, the same for every step: the permutations whose objects fit the ground-truth
  parameter types in *every* step that uses the action; identity preferred, then the fewest
  moved arguments. Extra generated arguments may be dropped (fewest first); a ground-truth
  parameter with no generated argument is filled only when exactly one object has its type;
* **objects** by name, else by structure (:mod:`tapas_mcp.planning.mapping.objects`) when the
  generated problem's facts are given.

Several mappings can fit (blocksworld ``stack(x, y)``: identity and swap both type-check); they
are returned best first, at most ``max_candidates``, and the caller validates them in that order
(a plan counts as valid when one of these few renamings is valid in the ground truth; the record
says which one and how many were tried). Where no mapping fits, the result says why, never a pass.
Every :class:`~tapas_mcp.planning.mapping.info.PlanMapping` says which objects were renamed by
name, which by structure (with the facts that support it) and which were dropped.
"""

from __future__ import annotations

from tapas_mcp.planning.mapping.info import ActionMapping, GroundTruthInfo, PlanMapping, ProblemFacts
from tapas_mcp.planning.mapping.names import gt_action_candidates, object_map
from tapas_mcp.planning.mapping.objects import Structure, drops
from tapas_mcp.results import PlanStep

__all__ = ["MAX_CANDIDATES", "assignments", "map_plan", "unnamed_objects"]

MAX_CANDIDATES = 6
_MAX_ASSIGNMENTS = 50_000


def assignments(m: int, n: int, allowed: list[set[int]] | None = None,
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
    cands = gt_action_candidates(action, gt)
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
            for order in assignments(m, n, allowed, fillable):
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


def unnamed_objects(steps: list[PlanStep], gt: GroundTruthInfo) -> list[str]:
    """The plan's objects that match no ground-truth object by name."""
    return object_map({a for s in steps for a in s.args}, gt)[1]


def map_plan(steps: list[PlanStep], gt: GroundTruthInfo, *, generated: ProblemFacts | None = None,
             max_candidates: int = MAX_CANDIDATES) -> list[PlanMapping]:
    """Candidate renamings of ``steps`` into ground-truth names, best first (at most
    ``max_candidates``). When none exists: one ``PlanMapping(ok=False, reason=...)``.

    ``generated``: the generated problem's facts; with them (and ``gt.facts``) objects that match
    no ground-truth name are mapped by structure, and singleton objects of a type the ground
    truth lacks are dropped (see the module docstring)."""
    if not steps:
        return [PlanMapping(ok=True)]
    names = {a for s in steps for a in s.args}
    objmap, missing = object_map(names, gt)
    dropped: dict[str, str] = {}
    method, why, extra = "names", {o: "name" for o in objmap}, {}
    alternatives: list[dict[str, str]] = [objmap]
    if missing and generated is not None and gt.facts is not None:
        dropped = drops(names, missing, generated, gt)
        missing = [m for m in missing if m not in dropped]
        if missing:
            # every generated object takes part: those only in the facts constrain the others
            in_facts = set(generated.objects) | {x for a in generated.init + generated.goal for x in a[1:]}
            fact_map, fact_missing = object_map(in_facts - {m.lower() for m in missing}, gt)
            fixed = {k.lower(): v.lower() for k, v in {**fact_map, **objmap}.items()}
            low_drop = {d.lower() for d in dropped}
            variables = sorted(({m.lower() for m in missing} | set(fact_missing)) - low_drop - set(fixed))
            st = Structure(generated, gt, fixed, variables, low_drop)
            assign, info = st.solve()
            if assign is None:
                return [PlanMapping(ok=False, objects=objmap, dropped=dropped, method="structure",
                                    reason=f"{len(missing)} plan object(s) match no ground-truth object by name "
                                           f"({', '.join(missing[:6])}) and by structure: {info['reason']}")]
            structural = {m: st.low[assign[m.lower()]] for m in missing}
            alternatives = [{**objmap, **structural}]
            method = "structure"
            why |= {m: info["why"][m.lower()] for m in missing}
            extra = {"predicates": info["predicates"], "facts_matched": info["facts_matched"]}
            missing = []
        steps = [s.model_copy(update={"args": [a for a in s.args if a not in dropped]}) for s in steps]
    if missing:
        shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
        hint = "" if generated is not None else " (no generated facts given to map them by structure)"
        return [PlanMapping(ok=False, objects=objmap,
                            reason=f"{len(missing)} plan object(s) match no ground-truth object: {shown}{hint}")]
    out: list[PlanMapping] = []
    first_failure: PlanMapping | None = None
    for objs in alternatives:
        got = _map_with_objects(steps, gt, objs, max_candidates - len(out))
        for m in got:
            m.method, m.object_why, m.dropped = method, {k: why.get(k, "name") for k in objs}, dropped
            m.predicates, m.facts_matched = extra.get("predicates", {}), extra.get("facts_matched")
        if got and got[0].ok:
            out += got
        elif first_failure is None and got:
            first_failure = got[0]
        if len(out) >= max_candidates:
            break
    return out or [first_failure]


def _map_with_objects(steps: list[PlanStep], gt: GroundTruthInfo, objmap: dict[str, str],
                      max_candidates: int) -> list[PlanMapping]:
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
