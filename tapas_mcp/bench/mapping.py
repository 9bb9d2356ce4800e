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

**Structure** (when some plan objects match no ground-truth name: a model names the objects the
text leaves unnamed itself, ``flat1``/``intact1``/``hub1``; ``robot1_left``): the generated
problem's initial-state and goal facts (:class:`ProblemFacts`, read from its PDDL) are matched to
the ground truth's. Each generated predicate is mapped onto a ground-truth predicate with an
argument order (name, types and the facts' support decide); then the unnamed objects get a
type-consistent, injective assignment to the unused ground-truth objects that maximises the
number of generated facts that, renamed, are ground-truth facts (constraint propagation plus a
bounded branch-and-bound search; :data:`SEARCH_NODES`). Symmetric objects (nine identical hubs)
are told apart by those plan-independent facts first, then by the names' shared digits/words,
then by name order, so the choice is deterministic. A generated object that has no ground-truth
counterpart and is the only one of a type the ground truth lacks (the one ``rover`` of every
action, a ``robot`` in a one-robot domain) is *dropped* from the plan's arguments and its facts.
Every :class:`PlanMapping` says which objects were renamed by name, which by structure (with the
facts that support it) and which were dropped. The mapping never decides success: the caller
validates each candidate in the ground truth.

Pure Python on plain data (:class:`GroundTruthInfo`); :func:`ground_truth_info` builds that from
the ground-truth PDDL with our reader.
"""

from __future__ import annotations

import functools
import itertools
import re
import time
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.results import PlanStep

__all__ = [
    "MAX_CANDIDATES",
    "ActionMapping",
    "GroundTruthInfo",
    "PlanMapping",
    "ProblemFacts",
    "SEARCH_NODES",
    "facts_from_pddl",
    "ground_truth_info",
    "map_plan",
    "name_tokens",
    "normalise_name",
    "unnamed_objects",
]

MAX_CANDIDATES = 6
_STOP = frozenset({"to", "from", "the", "a", "an", "on", "onto", "in", "into", "at", "of", "with", "by", "for"})
_MAX_ASSIGNMENTS = 50_000
#: node budget of the structural object search (then the best assignment found so far is used)
SEARCH_NODES = 20_000
#: values tried per object in the search, best first (the rest only when these run out)
SEARCH_BRANCH = 3
_SEARCH_S = 0.5
_MAX_PDDL_CHARS = 2_000_000


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ProblemFacts(_M):
    """The facts of one problem, read from its PDDL (names lower-cased, as PDDL compares them).

    ``objects``: object (constants included) -> type; ``parents``: type -> parent; ``predicates``:
    predicate -> declared argument types; ``init``/``goal``: atoms ``[predicate, *args]`` (the
    initial state's true atoms and numeric assignments; the goal's positive atoms).
    """

    objects: dict[str, str] = Field(default_factory=dict)
    parents: dict[str, str | None] = Field(default_factory=dict)
    predicates: dict[str, list[str]] = Field(default_factory=dict)
    init: list[list[str]] = Field(default_factory=list)
    goal: list[list[str]] = Field(default_factory=list)


class GroundTruthInfo(_M):
    """What the mapping needs from a ground-truth domain + problem (original PDDL names).

    ``actions``: action -> alternatives of parameter type lists (several when an ``either``
    parameter was expanded); ``objects``: object (constants included) -> type; ``parents``:
    type -> parent type (``None`` at the root); ``facts``: the problem's facts (structural
    mapping; ``None``: names only).
    """

    actions: dict[str, list[list[str]]]
    objects: dict[str, str]
    parents: dict[str, str | None] = Field(default_factory=dict)
    facts: ProblemFacts | None = None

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
    method: str = Field(default="names", description="'names' or 'structure' (some objects mapped by facts)")
    object_why: dict[str, str] = Field(default_factory=dict, description="generated object -> why it maps so")
    dropped: dict[str, str] = Field(default_factory=dict, description="generated object -> why it was dropped")
    predicates: dict[str, str] = Field(default_factory=dict, description="generated predicate -> 'gt(order)'")
    facts_matched: str | None = Field(default=None, description="generated facts that are ground-truth facts")

    def describe(self) -> dict[str, Any]:
        """Compact, JSON-ready: {generated action: 'gt(order)'}, the renamed objects and why."""
        acts = {}
        for a, m in self.actions.items():
            order = ",".join("*" if i is None else str(i) for i in m.order)
            acts[a] = f"{m.gt_action}({order})" + (" ~tokens" if m.name_match == "tokens" else "")
        out: dict[str, Any] = {"method": self.method, "actions": acts,
                               "objects": {k: v for k, v in self.objects.items() if k != v}}
        if self.method == "structure":
            out |= {"objects_why": self.object_why, "predicates": self.predicates,
                    "facts_matched": self.facts_matched}
        if self.dropped:
            out["dropped"] = self.dropped
        return out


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


def unnamed_objects(steps: list[PlanStep], gt: GroundTruthInfo) -> list[str]:
    """The plan's objects that match no ground-truth object by name."""
    return _object_map({a for s in steps for a in s.args}, gt)[1]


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
    objmap, missing = _object_map(names, gt)
    dropped: dict[str, str] = {}
    method, why, extra = "names", {o: "name" for o in objmap}, {}
    alternatives: list[dict[str, str]] = [objmap]
    if missing and generated is not None and gt.facts is not None:
        dropped = _drops(names, missing, generated, gt)
        missing = [m for m in missing if m not in dropped]
        if missing:
            # every generated object takes part: those only in the facts constrain the others
            in_facts = set(generated.objects) | {x for a in generated.init + generated.goal for x in a[1:]}
            fact_map, fact_missing = _object_map(in_facts - {m.lower() for m in missing}, gt)
            fixed = {k.lower(): v.lower() for k, v in {**fact_map, **objmap}.items()}
            low_drop = {d.lower() for d in dropped}
            variables = sorted(({m.lower() for m in missing} | set(fact_missing)) - low_drop - set(fixed))
            st = _Structure(generated, gt, fixed, variables, low_drop)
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

# ------------------------------------------------------------------------------------ facts (PDDL text)


def _sexprs(text: str) -> list:
    """Nested lists of lower-cased tokens (comments removed); unbalanced text is closed silently."""
    text = re.sub(r";[^\n]*", " ", text[:_MAX_PDDL_CHARS].lower())
    stack: list[list] = [[]]
    for tok in re.findall(r"\(|\)|[^\s()]+", text):
        if tok == "(":
            stack.append([])
        elif tok == ")":
            if len(stack) > 1:
                done = stack.pop()
                stack[-1].append(done)
        else:
            stack[-1].append(tok)
    while len(stack) > 1:
        done = stack.pop()
        stack[-1].append(done)
    return stack[0]


def _typed_names(items: list) -> list[tuple[str, str]]:
    """``a b - t c`` -> [(a, t), (b, t), (c, object)] (``either``: its first type)."""
    out: list[tuple[str, str]] = []
    pending: list[str] = []
    tokens = iter(items)
    for tok in tokens:
        if tok != "-":
            if isinstance(tok, str):
                pending.append(tok)
            continue
        typ = next(tokens, "object")
        if isinstance(typ, list):  # (either a b)
            typ = typ[1] if len(typ) > 1 and isinstance(typ[1], str) else "object"
        out.extend((name, str(typ)) for name in pending)
        pending = []
    return out + [(name, "object") for name in pending]


def _sections(tree: list, kind: str) -> dict[str, list]:
    for node in tree:
        if isinstance(node, list) and node and node[0] == "define":
            if len(node) > 1 and isinstance(node[1], list) and node[1] and node[1][0] == kind:
                return {n[0]: n[1:] for n in node[2:] if isinstance(n, list) and n and isinstance(n[0], str)}
    return {}


def _atom(node: Any) -> list[str] | None:
    if isinstance(node, list) and node and all(isinstance(x, str) for x in node) and not node[0].startswith(":"):
        return list(node)
    return None


def _goal_atoms(node: Any, out: list[list[str]]) -> None:
    if not isinstance(node, list) or not node:
        return
    head = node[0]
    if head == "and":
        for n in node[1:]:
            _goal_atoms(n, out)
    elif head in ("not", "or", "imply", "exists", "forall", "preference", "=", "<", ">", "<=", ">="):
        return
    else:
        a = _atom(node)
        if a is not None:
            out.append(a)


def facts_from_pddl(domain_pddl: str, problem_pddl: str) -> ProblemFacts:
    """The objects, predicate signatures, initial atoms and positive goal atoms of a problem.

    A small reader of the PDDL *text* (no parser runs on it): the structural mapping only needs
    these facts, and an unusual construct is skipped rather than rejected.
    """
    dom = _sections(_sexprs(domain_pddl or ""), "domain")
    prob = _sections(_sexprs(problem_pddl or ""), "problem")
    parents: dict[str, str | None] = {"object": None}
    for name, parent in _typed_names(dom.get(":types", [])):
        parents[name] = parent if parent != name else None
        parents.setdefault(parent, None)
    objects = dict(_typed_names(dom.get(":constants", [])))
    objects.update(_typed_names(prob.get(":objects", [])))
    predicates: dict[str, list[str]] = {}
    for sec in (":predicates", ":functions"):
        for p in dom.get(sec, []):
            if isinstance(p, list) and p and isinstance(p[0], str):
                predicates[p[0]] = [t for _, t in _typed_names(p[1:])]
    init: list[list[str]] = []
    for node in prob.get(":init", []):
        a = _atom(node)
        if a is not None:
            init.append(a)
        elif isinstance(node, list) and len(node) == 3 and node[0] == "=" and _atom(node[1]) is not None:
            init.append(_atom(node[1]))  # a numeric fluent's initial value: its arguments matter here
    goal: list[list[str]] = []
    for node in prob.get(":goal", []):
        _goal_atoms(node, goal)
    for o, t in objects.items():
        parents.setdefault(t, "object" if t != "object" else None)
    return ProblemFacts(objects=objects, parents=parents, predicates=predicates, init=init, goal=goal)


# ------------------------------------------------------------------------------------ structure


def _digits(name: str) -> tuple[str, ...]:
    return tuple(re.findall(r"\d+", name))


def _affinity(gen: str, gt: str) -> int:
    """How much two object names have in common (shared numbers and words): ties only."""
    score = 2 if _digits(gen) and _digits(gen) == _digits(gt) else 0
    return score + len(_words(gen) & _words(gt))


@functools.lru_cache(maxsize=4096)
def _words(name: str) -> frozenset[str]:
    return frozenset({re.sub(r"\d+", "", t) for t in name_tokens(name)} - {""})


def _type_matches(gen_type: str, gt_types: set[str]) -> str | None:
    """The ground-truth type a generated type names (normalised equal, else the same word tokens)."""
    if gen_type == "object":
        return "object"
    n = normalise_name(gen_type)
    for t in sorted(gt_types):
        if normalise_name(t) == n:
            return t
    mine = name_tokens(gen_type)
    for t in sorted(gt_types):
        theirs = name_tokens(t)
        if mine and theirs and (mine <= theirs or theirs <= mine):
            return t
    return None


class _Fact:
    __slots__ = ("section", "pred", "gen", "slots", "vars")

    def __init__(self, section: str, pred: str, gen: list[str]) -> None:
        self.section = section
        self.pred = pred  # generated predicate key "name/arity"
        self.gen = gen  # generated argument names (after drops)
        self.slots: list[tuple[str, str | None]] = []  # per GT position: ("fixed", gt) | ("var", v) | ("wild", None)
        self.vars: tuple[str, ...] = ()


class _Structure:
    """Object assignment by facts: see the module docstring (``Structure``)."""

    def __init__(self, gen: ProblemFacts, gt: GroundTruthInfo, fixed: dict[str, str], variables: list[str],
                 dropped: set[str]) -> None:
        self.gen, self.gt = gen, gt
        facts = gt.facts or ProblemFacts()
        self.low = {o.lower(): o for o in gt.objects}
        self.gt_type = {o.lower(): t for o, t in gt.objects.items()}
        for o, t in facts.objects.items():
            self.gt_type.setdefault(o, t)
        self.fixed = dict(fixed)  # gen (lower) -> gt (lower)
        self.variables = list(variables)
        self.dropped = dropped
        # ground-truth facts per section and predicate, with an index (position, value) -> tuple ids
        self.gt_facts: dict[tuple[str, str], list[tuple[str, ...]]] = {}
        self.gt_sets: dict[tuple[str, str], set[tuple[str, ...]]] = {}
        self.arity: dict[str, int] = {}
        self.pos_types: dict[tuple[str, int], set[str]] = {}
        for section, atoms in (("init", facts.init), ("goal", facts.goal)):
            for a in atoms:
                q, args = a[0], tuple(a[1:])
                self.gt_facts.setdefault((section, q), []).append(args)
                self.arity.setdefault(q, len(args))
                for j, o in enumerate(args):
                    if o in self.gt_type:
                        self.pos_types.setdefault((q, j), set()).add(self.gt_type[o])
        for (section, q), ts in self.gt_facts.items():
            self.gt_sets[(section, q)] = set(ts)
        self.index: dict[tuple[str, str, int, str], set[int]] = {}
        for key, ts in self.gt_facts.items():
            for i, t in enumerate(ts):
                for j, o in enumerate(t):
                    self.index.setdefault((*key, j, o), set()).add(i)
        self.declared = {q: ts for q, ts in facts.predicates.items()}
        gt_types = set(gt.parents) | set(gt.objects.values()) | {"object"}
        # generated type -> allowed ground-truth types (None: any)
        self.allowed: dict[str, set[str] | None] = {}
        for v in self.variables:
            self.allowed[v] = self._allowed_types(gen.objects.get(v, "object"), gt_types)
        # generated facts (dropped objects projected out), keyed by predicate name/arity
        self.facts_by_pred: dict[str, list[_Fact]] = {}
        for section, atoms in (("init", gen.init), ("goal", gen.goal)):
            for a in atoms:
                args = [x for x in a[1:] if x not in dropped]
                key = f"{a[0]}/{len(args)}"
                self.facts_by_pred.setdefault(key, []).append(_Fact(section, key, args))
        self.pred_map: dict[str, tuple[str, tuple[int, ...]] | None] = {}

    # -- types ------------------------------------------------------------------------
    def _allowed_types(self, gen_type: str, gt_types: set[str]) -> set[str] | None:
        t: str | None = gen_type
        seen: set[str] = set()
        while t is not None and t not in seen and t != "object":
            seen.add(t)
            hit = _type_matches(t, gt_types)
            if hit is not None and hit != "object":
                return {x for x in gt_types if self.gt.is_a(x, hit)}
            imgs = {self.gt_type.get(g) for o, g in self.fixed.items() if self.gen.objects.get(o) == t}
            imgs.discard(None)
            if imgs:
                return {x for x in gt_types if any(self.gt.is_a(x, i) for i in imgs)}
            t = self.gen.parents.get(t)
        return None

    def _type_ok(self, v: str, g: str) -> bool:
        allowed = self.allowed.get(v)
        return allowed is None or self.gt_type.get(g) in allowed

    def _pos_ok(self, q: str, j: int, g_type: str | None) -> bool:
        if g_type is None:
            return True
        decl = self.declared.get(q)
        if decl and j < len(decl) and decl[j] != "object":
            return self.gt.is_a(g_type, decl[j])
        seen = self.pos_types.get((q, j))
        return not seen or g_type in seen

    # -- predicates -------------------------------------------------------------------
    def _slot(self, gen_arg: str) -> tuple[str, str | None]:
        if gen_arg in self.fixed:
            return ("fixed", self.fixed[gen_arg])
        if gen_arg in self.allowed:
            return ("var", gen_arg)
        if gen_arg in self.low:  # a ground-truth name used only in the facts
            return ("fixed", gen_arg)
        return ("wild", None)

    def _support(self, facts: list[_Fact], q: str, perm: tuple[int, ...], assign: dict[str, str]) -> int:
        n = 0
        for f in facts:
            ts = self.gt_facts.get((f.section, q))
            if not ts:
                continue
            known: list[tuple[int, str]] = []
            ok = True
            for j, i in enumerate(perm):
                a = f.gen[i]
                kind, g = self._slot(a)
                if kind == "var" and a in assign:
                    kind, g = "fixed", assign[a]
                if kind == "fixed":
                    known.append((j, g))
                elif kind == "var":
                    allowed = self.allowed.get(a)
                    if allowed is not None and not any(self._pos_ok(q, j, t) for t in allowed):
                        ok = False
            if not ok:
                continue
            if not known:
                n += 1
                continue
            ids = None
            for j, g in known:
                s = self.index.get((f.section, q, j, g), set())
                ids = s if ids is None else ids & s
                if not ids:
                    break
            n += bool(ids)
        return n

    def choose_predicates(self, assign: dict[str, str] | None = None) -> bool:
        """(Re)choose each generated predicate's ground-truth predicate and order; True if changed."""
        changed = False
        for key, facts in self.facts_by_pred.items():
            name, k = key.rsplit("/", 1)
            k = int(k)
            opts: list[tuple[float, str, tuple[int, ...]]] = []
            for q, ar in sorted(self.arity.items()):
                if ar != k:
                    continue
                nq, ng = normalise_name(q), normalise_name(name)
                mine, theirs = name_tokens(name), name_tokens(q)
                if nq == ng:
                    nscore = 3.0
                elif mine and theirs and mine & theirs:
                    nscore = 1.0 + len(mine & theirs) / len(mine | theirs)
                elif nq and ng and (ng.startswith(nq) or nq.startswith(ng)):
                    nscore = 0.5
                else:
                    nscore = 0.0
                perms = list(itertools.permutations(range(k))) if k <= 4 else [tuple(range(k))]
                for perm in perms:
                    sup = self._support(facts, q, perm, assign or {})
                    frac = sup / len(facts)
                    if frac == 0 and nscore < 3.0:
                        continue
                    ident = 0.01 if perm == tuple(range(k)) else 0.0
                    opts.append((2.0 * frac + nscore + ident, q, perm))
            opts.sort(key=lambda o: (-o[0], o[1], o[2]))
            best = (opts[0][1], opts[0][2]) if opts else None
            if self.pred_map.get(key, "unset") != best:
                changed = True
            self.pred_map[key] = best
        self._bind_facts()
        return changed

    def _bind_facts(self) -> None:
        self.facts: list[_Fact] = []
        for key, facts in self.facts_by_pred.items():
            pm = self.pred_map.get(key)
            if pm is None:
                continue
            q, perm = pm
            for f in facts:
                f.slots = [self._slot(f.gen[i]) for i in perm]
                f.vars = tuple(sorted({g for kind, g in f.slots if kind == "var"}))
                if (f.section, q) in self.gt_facts:
                    self.facts.append(f)

    # -- search -----------------------------------------------------------------------
    def _holds_fixed(self, f: _Fact) -> bool:
        """A fact without unnamed objects: true in the ground truth (a wildcard matches anything)?"""
        q = self.pred_map[f.pred][0]
        ids = None
        for j, (kind, g) in enumerate(f.slots):
            if kind == "fixed":
                s = self.index.get((f.section, q, j, g), set())
                ids = s if ids is None else ids & s
                if not ids:
                    return False
        return ids is None and bool(self.gt_facts.get((f.section, q))) or bool(ids)

    def _values(self, f: _Fact, v: str, assign: dict[str, str]) -> set[str]:
        """Ground-truth values of ``v`` that keep fact ``f`` possible under ``assign``."""
        q = self.pred_map[f.pred][0]
        ts = self.gt_facts[(f.section, q)]
        ids = None
        vpos = []
        for j, (kind, g) in enumerate(f.slots):
            if kind == "var" and g in assign:
                kind, g = "fixed", assign[g]
            if kind == "fixed":
                s = self.index.get((f.section, q, j, g), set())
                ids = s if ids is None else ids & s
                if not ids:
                    return set()
            elif kind == "var" and g == v:
                vpos.append(j)
        cand = range(len(ts)) if ids is None else ids
        out = set()
        for i in cand:
            t = ts[i]
            val = t[vpos[0]]
            if all(t[j] == val for j in vpos[1:]):
                out.add(val)
        return out

    def _signatures(self) -> tuple[dict[str, dict], dict[str, dict]]:
        """Per object, how often it occurs at each (section, ground-truth predicate, position):
        the generated objects' under the chosen predicate mapping, the ground-truth objects'."""
        gen: dict[str, dict] = {v: {} for v in self.variables}
        for f in self.facts:
            q = self.pred_map[f.pred][0]
            for j, (kind, g) in enumerate(f.slots):
                if kind == "var":
                    k = (f.section, q, j)
                    gen[g][k] = gen[g].get(k, 0) + 1
        gt: dict[str, dict] = {}
        for (section, q), ts in self.gt_facts.items():
            for t in ts:
                for j, o in enumerate(t):
                    d = gt.setdefault(o, {})
                    d[(section, q, j)] = d.get((section, q, j), 0) + 1
        return gen, gt

    def search(self, nodes: int = SEARCH_NODES, seconds: float = _SEARCH_S) -> tuple[dict[str, str] | None, int, bool]:
        """(best assignment, facts satisfied by it, search complete)."""
        used0 = set(self.fixed.values())
        domains = {v: [g for g in sorted(self.low) if g not in used0 and self._type_ok(v, g)] for v in self.variables}
        by_var: dict[str, list[int]] = {v: [] for v in self.variables}
        for i, f in enumerate(self.facts):
            for v in f.vars:
                by_var[v].append(i)
        sig_gen, sig_gt = self._signatures()

        def distance(v: str, g: str) -> int:
            a, b = sig_gen[v], sig_gt.get(g, {})
            return sum(abs(a.get(k, 0) - b.get(k, 0)) for k in a.keys() | b.keys()
                       if k[1] in self.used_preds)

        self.used_preds = {pm[0] for pm in self.pred_map.values() if pm}
        memo: dict[tuple[str, str], tuple[int, int]] = {}

        def rank(v: str, g: str) -> tuple[int, int]:
            """(fact-profile distance, -name affinity), computed on first use."""
            r = memo.get((v, g))
            if r is None:
                r = memo[(v, g)] = (distance(v, g), -_affinity(v, self.low[g]))
            return r
        # static order: the most constrained first, then the variables most connected to those chosen
        order: list[str] = []
        left = set(self.variables)
        while left:
            def key(v: str) -> tuple:
                links = sum(1 for i in by_var[v] for w in self.facts[i].vars if w in order)
                return (-links, -len(by_var[v]), len(domains[v]), v)
            nxt = min(left, key=key)
            order.append(nxt)
            left.discard(nxt)
        state = [0] * len(self.facts)  # 0 open, 1 satisfied, -1 impossible
        counters = {"sat": 0, "bad": 0, "nodes": 0}
        for i, f in enumerate(self.facts):  # facts without unnamed objects: decided from the start
            if not f.vars:
                hit = self._holds_fixed(f)
                state[i] = 1 if hit else -1
                counters["sat" if hit else "bad"] += 1
        best: dict[str, Any] = {"score": -1, "assign": None}
        assign: dict[str, str] = {}
        used = set(used0)
        deadline = time.perf_counter() + seconds
        total = len(self.facts)
        complete = True

        def out_of_budget() -> bool:
            """The budget counts once a first full assignment exists (10x before: a dead end)."""
            scale = 1 if best["assign"] is not None else 10
            return counters["nodes"] >= nodes * scale or time.perf_counter() > deadline + (scale - 1) * seconds / 2

        def rec(depth: int, disc: int) -> None:
            nonlocal complete
            if out_of_budget():
                complete = False
                return
            counters["nodes"] += 1
            if total - counters["bad"] <= best["score"]:
                return  # the upper bound cannot beat the best assignment found
            if depth == len(order):
                best["score"], best["assign"] = counters["sat"], dict(assign)
                return
            v = order[depth]
            fs = by_var[v]
            support = {i: self._values(self.facts[i], v, assign) for i in fs if state[i] == 0}
            scored = []
            for g in domains[v]:
                if g in used:
                    continue
                hits = sum(1 for s in support.values() if g in s)
                scored.append((-hits, *rank(v, g), g))
            scored.sort()
            if len(scored) > SEARCH_BRANCH:
                complete = False
                scored = scored[:SEARCH_BRANCH]
            for k, (*_, g) in enumerate(scored):
                if k > disc:  # limited discrepancy: at most `disc` second-best choices on this path
                    complete = False
                    break
                assign[v] = g
                used.add(g)
                changed = []
                for i, s in support.items():
                    f = self.facts[i]
                    if g not in s:
                        state[i] = -1
                        counters["bad"] += 1
                        changed.append(i)
                    elif all(w in assign for w in f.vars):
                        state[i] = 1
                        counters["sat"] += 1
                        changed.append(i)
                rec(depth + 1, disc - (k > 0))
                for i in changed:
                    counters["sat" if state[i] == 1 else "bad"] -= 1
                    state[i] = 0
                used.discard(g)
                del assign[v]
                if out_of_budget():
                    complete = False
                    return

        if any(not domains[v] for v in self.variables):
            return None, 0, True
        for disc in (0, 1, 2, len(order)):  # greedy first, then paths with more and more deviations
            complete = True
            rec(0, disc)
            if best["score"] == total or out_of_budget():
                break
        return best["assign"], max(best["score"], 0), complete

    def solve(self) -> tuple[dict[str, str] | None, dict[str, Any]]:
        """The assignment and what supports it (predicates, facts matched, per-object facts)."""
        self.choose_predicates()
        assign, complete = None, True
        deadline = time.perf_counter() + _SEARCH_S
        for _ in range(3):
            assign, score, complete = self.search(seconds=max(0.05, deadline - time.perf_counter()))
            if assign is None or score == len(self.facts) or time.perf_counter() > deadline:
                break  # every fact holds: no other predicate mapping can do better
            if not self.choose_predicates(assign):
                break
        if assign is None:
            empty = [v for v in self.variables if not any(g not in set(self.fixed.values()) and self._type_ok(v, g)
                                                          for g in self.low)]
            why = (f"no unused ground-truth object of a fitting type for {', '.join(empty)}" if empty
                   else f"no injective assignment: {len(self.variables)} unnamed object(s) "
                        f"({', '.join(self.variables[:6])}) for fewer unused ground-truth objects of fitting types")
            return None, {"reason": why}
        full = {**self.fixed, **assign}
        per: dict[str, list[str]] = {v: [] for v in self.variables}
        per_total: dict[str, int] = {v: 0 for v in self.variables}
        matched = total = 0
        for key, facts in self.facts_by_pred.items():
            pm = self.pred_map.get(key)
            for f in facts:
                total += 1
                if pm is None:
                    continue
                q, perm = pm
                args = tuple(full.get(f.gen[i], f.gen[i] if f.gen[i] in self.low else "?") for i in perm)
                hit = args in self.gt_sets.get((f.section, q), set())
                matched += hit
                for v in {a for a in f.gen if a in per}:
                    per_total[v] += 1
                    if hit:
                        per[v].append(q)
        why = {v: (f"structure: {len(per[v])}/{per_total[v]} of its facts hold "
                                                    f"in the ground truth" + (f" ({', '.join(sorted(set(per[v])))})"
                                                                              if per[v] else ""))
               for v in self.variables}
        preds = {key.rsplit("/", 1)[0]: (f"{pm[0]}({','.join(map(str, pm[1]))})" if pm else "-")
                 for key, pm in self.pred_map.items()}
        return assign, {"why": why, "predicates": preds, "facts_matched": f"{matched}/{total}",
                        "search_complete": complete}


def _drops(names: set[str], missing: list[str], gen: ProblemFacts, gt: GroundTruthInfo) -> dict[str, str]:
    """Generated objects with no ground-truth counterpart that are the only one of a type the
    ground truth lacks: they are left out of the plan (and of the facts)."""
    gt_types = set(gt.parents) | set(gt.objects.values()) | {"object"}
    out = {}
    for n in missing:
        t = gen.objects.get(n.lower())
        if t is None or t == "object":
            continue
        same = [o for o, ty in gen.objects.items() if ty == t]
        if len(same) == 1 and _type_matches(t, gt_types) is None:
            out[n] = f"the only object of type {t!r}, a type the ground truth does not have: dropped"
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
    return GroundTruthInfo(actions=actions, objects=objects, parents=parents,
                           facts=facts_from_pddl(domain_pddl, problem_pddl))


# ------------------------------------------------------------------------------------ speed bench


def _renamed_case(gt: GroundTruthInfo, *, predicates: bool, seed: int = 0) -> tuple[list[PlanStep], ProblemFacts, dict[str, str]]:
    """A model-like formulation of a ground-truth problem for timing: every object renamed to a
    name that shares nothing with the original (and, with ``predicates``, every predicate renamed
    ``is_<name>`` with binary arguments reversed); a pseudo-plan that uses every object once
    (type-consistent arguments, not a valid plan: the mapper does not look at validity)."""
    import random

    rnd = random.Random(seed)
    facts = gt.facts or ProblemFacts()
    names = sorted(facts.objects)
    shuffled = names[:]
    rnd.shuffle(shuffled)
    new = {o: f"thing{i:03d}x" for i, o in enumerate(shuffled)}

    def pred(a: list[str]) -> list[str]:
        args = [new.get(x, x) for x in a[1:]]
        if predicates:
            return [f"is_{a[0]}", *(args[::-1] if len(args) == 2 else args)]
        return [a[0], *args]

    gen = ProblemFacts(objects={new[o]: t for o, t in facts.objects.items()}, parents=facts.parents,
                       init=[pred(a) for a in facts.init], goal=[pred(a) for a in facts.goal])
    low = {o.lower(): o for o in gt.objects}
    steps: list[PlanStep] = []
    for o in names:
        for action, alts in sorted(gt.actions.items()):
            types = alts[0]
            slot = next((j for j, t in enumerate(types) if gt.fits(low.get(o, o), t)), None)
            if slot is None:
                continue
            args = []
            for j, t in enumerate(types):
                pick = o if j == slot else next((x for x in names if gt.fits(low.get(x, x), t)), None)
                args.append(new.get(pick, pick) if pick else o)
            steps.append(PlanStep(index=len(steps), action=action, args=args))
            break
    return steps, gen, {v: low.get(k, k) for k, v in new.items()}


def measure(data_dir: str | None = None, *, min_objects: int = 20, out: Any = None) -> list[dict[str, Any]]:
    """Time :func:`map_plan` by structure on every LLM+P problem with ``min_objects`` or more
    objects (all of them renamed); prints one line per problem and returns the rows."""
    import sys

    from tapas_mcp.bench.llmp import Dataset, default_data_dir

    out = out or sys.stdout
    data = Dataset(data_dir or default_data_dir())
    rows = []
    for d in data.domain_names():
        for n in data.problems(d):
            dom, prob = data.domain_pddl(d), data.problem_pddl(d, n)
            if len(facts_from_pddl(dom, prob).objects) < min_objects:
                continue
            gt = ground_truth_info(dom, prob)
            for preds in (False, True):
                steps, gen, truth = _renamed_case(gt, predicates=preds)
                t0 = time.perf_counter()
                got = map_plan(steps, gt, generated=gen)
                dt = time.perf_counter() - t0
                m = got[0]
                same = sum(1 for k, v in m.objects.items() if truth.get(k) == v) if m.ok else 0
                row = {"domain": d, "problem": n, "objects": len(gen.objects), "renamed_predicates": preds,
                       "seconds": round(dt, 4), "ok": m.ok, "facts_matched": m.facts_matched,
                       "objects_as_original": f"{same}/{len(m.objects) if m.ok else len(truth)}"}
                rows.append(row)
                print(f"{d:12s} p{n:02d} {row['objects']:3d} objects  predicates "
                      f"{'renamed' if preds else 'kept   '}  {dt * 1000:7.1f} ms  facts {m.facts_matched}  "
                      f"objects as the original {row['objects_as_original']}", file=out)
    if rows:
        worst = max(rows, key=lambda r: r["seconds"])
        big = [r for r in rows if r["objects"] >= 40]
        print(f"{len(rows)} cases; slowest {worst['seconds'] * 1000:.0f} ms ({worst['domain']} p{worst['problem']:02d}, "
              f"{worst['objects']} objects); 40+ objects: max "
              f"{max((r['seconds'] for r in big), default=0) * 1000:.0f} ms over {len(big)} cases (target <= 1000 ms)",
              file=out)
    return rows


def main(argv: list[str] | None = None) -> int:
    """``tapas-mcp bench mapping``: the structural mapper's time per problem (target <= 1 s at 40 objects)
    and the step correspondence's time per judgement of an ~80-step barman and ~100-step termes
    plan (target <= 2 s p95)."""
    import argparse

    from tapas_mcp.bench._common import BenchError

    ap = argparse.ArgumentParser(prog="tapas-mcp bench mapping", description=main.__doc__)
    ap.add_argument("--data", default=None, help="LLM+P data directory (as bench llmp --data)")
    ap.add_argument("--min-objects", type=int, default=20, help="only problems with at least this many objects")
    ap.add_argument("--only", choices=("structure", "steps"), default=None,
                    help="only the structural mapper's figures, or only the step correspondence's (default: both)")
    ap.add_argument("--repeat", type=int, default=5, help="judgements per step-correspondence case (default 5)")
    args = ap.parse_args(argv)
    try:
        if args.only != "steps":
            measure(args.data, min_objects=args.min_objects)
        if args.only != "structure":
            from tapas_mcp.bench import steps

            steps.measure(args.data, repeat=max(1, args.repeat))
    except BenchError as exc:
        return exc.report("tapas-mcp bench mapping")
    return 0
