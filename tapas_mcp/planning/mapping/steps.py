"""Step correspondence: judge a plan whose actions have another *shape* than the ground truth's.

The schema-level renaming of :mod:`tapas_mcp.planning.mapping.plans` needs one fixed argument order per
generated action and the ground truth's arity. A generated model may cut an action differently:
barman's ``clean_shot(shot, hand, hand)`` has no beverage (the ground truth's
``clean-shot(shot, beverage, hand, hand)``), termes keeps heights as an integer fluent so
``move(from, to)`` stands for ``move``/``move-up``/``move-down`` and lacks their ``numb``
arguments, a symmetric ``cocktail_part(c, i)`` makes ``shake`` name its ingredients in the other
order. Here each generated *step* is matched to a ground-truth step instead:

* **actions**: the ground-truth actions whose names match (normalised equal first, then sharing
  the name's tokens: ``move`` -> ``move``, ``move-up``, ``move-down``); when no name matches, every
  ground-truth action (``structure``: the state decides which one applies);
* **arguments**: the step's mapped objects fill parameters of fitting types in any order (only
  the actions and assignments that place the most of them, among the actions of the same kind of
  match; identity and the fewest inversions first); the arguments no parameter can take are
  dropped; the parameters left over are filled with the objects for which the step is applicable
  in the current ground-truth state.

The search is depth-first over the steps, best choice first; a successor state already seen at
the same depth is pruned (its subtree failed). It is bounded in nodes and seconds: when a bound
is hit the verdict is ``budget``, never a guess. A completion counts when its final state
satisfies the ground-truth goal; the caller then validates the completed plan with the
ground-truth domain and problem (the same validator as every other verdict).

The ground-truth state is simulated here on a grounded STRIPS view (:class:`GroundModel`) of the
problem our PDDL reader (:func:`tapas_mcp.planning.pddl_io.load_pddl`) parsed: conjunctions of
(possibly negated) atoms as preconditions, add/delete effects (numeric cost effects ignored); a
domain beyond that raises :class:`Unsupported` and the plan is judged by the other methods only.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.planning.mapping.names import action_candidates
from tapas_mcp.planning.mapping.plans import assignments
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap
from tapas_mcp.results import PlanStep

__all__ = ["GroundModel", "STEP_NODES", "STEP_SECONDS", "StepJudgement", "Unsupported", "correspond",
           "step_action_candidates"]

#: search bounds: successor states generated, wall-clock seconds
STEP_NODES = 200_000
STEP_SECONDS = 1.5
#: groundings tried per (step, ground-truth action, argument assignment)
_MAX_FILLS = 64

Fact = tuple[str, ...]


class Unsupported(Exception):
    """The ground-truth domain uses a construct the grounded STRIPS view does not simulate."""


class _Schema:
    __slots__ = ("name", "params", "types", "pre", "add", "dele")

    def __init__(self, name: str, params: list[str], types: list[tuple[str, ...]]) -> None:
        self.name = name
        self.params = params  # parameter names
        self.types = types  # per parameter: the objects of its type (original names)
        self.pre: list[tuple[bool, str, tuple]] = []  # (positive, predicate, refs: int = parameter, str = object)
        self.add: list[tuple[str, tuple]] = []
        self.dele: list[tuple[str, tuple]] = []


def _ground(refs: tuple, args: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(args[r] if isinstance(r, int) else r for r in refs)


class GroundModel:
    """A grounded STRIPS view of a parsed ground-truth problem, in original PDDL names (``names``: the
    reader's map back, ``load_pddl(...).names``)."""

    def __init__(self, problem: Any, names: NameMap = NO_NAMES) -> None:
        self._obj = names.obj
        self.schemas: dict[str, list[_Schema]] = {}
        for a in problem.actions:
            params = [p.name for p in a.parameters]
            types = [tuple(sorted(names.obj(o.name) for o in problem.objects(p.type))) for p in a.parameters]
            s = _Schema(names.action(a.name), params, types)
            index = {p: i for i, p in enumerate(params)}
            for c in a.preconditions:
                for positive, atom in self._literals(c):
                    s.pre.append((positive, *self._atom(atom, index)))
            for e in a.effects:
                if e.fluent.type.is_bool_type():
                    if not e.condition.is_true() or not e.value.is_bool_constant():
                        raise Unsupported(f"{s.name}: conditional or computed effect {e}")
                    (s.add if e.value.bool_constant_value() else s.dele).append(self._atom(e.fluent, index))
                # numeric effects (action costs) do not change what is applicable
            self.schemas.setdefault(s.name, []).append(s)
        self.init: frozenset[Fact] = frozenset(
            (f.fluent().name, *(self._obj(x.object().name) for x in f.args))
            for f, v in problem.initial_values.items()
            if f.is_fluent_exp() and v.is_bool_constant() and v.bool_constant_value())
        self.goal: list[tuple[bool, Fact]] = []
        for g in problem.goals:
            for positive, atom in self._literals(g):
                pred, refs = self._atom(atom, {})
                self.goal.append((positive, (pred, *refs)))

    def _literals(self, node: Any) -> Iterator[tuple[bool, Any]]:
        if node.is_and():
            for x in node.args:
                yield from self._literals(x)
        elif node.is_not() and node.arg(0).is_fluent_exp():
            yield False, node.arg(0)
        elif node.is_fluent_exp():
            yield True, node
        elif node.is_bool_constant() and node.bool_constant_value():
            return
        else:
            raise Unsupported(f"condition {node} is not a conjunction of atoms")

    def _atom(self, node: Any, index: dict[str, int]) -> tuple[str, tuple]:
        refs: list[Any] = []
        for x in node.args:
            if x.is_parameter_exp():
                refs.append(index[x.parameter().name])
            elif x.is_object_exp():
                refs.append(self._obj(x.object().name))
            else:
                raise Unsupported(f"argument {x} of {node}")
        return node.fluent().name, tuple(refs)

    def goal_unmet(self, state: frozenset[Fact]) -> list[str]:
        return [("" if pos else "not ") + f"{f[0]}({', '.join(f[1:])})" for pos, f in self.goal
                if (f in state) != pos]

    def apply(self, s: _Schema, args: tuple[str, ...], state: frozenset[Fact]) -> frozenset[Fact]:
        dele = {(p, *_ground(r, args)) for p, r in s.dele}
        add = {(p, *_ground(r, args)) for p, r in s.add}
        return frozenset((state - dele) | add)

    def groundings(self, s: _Schema, partial: dict[int, str], state: frozenset[Fact],
                   index: dict[str, list[Fact]]) -> Iterator[tuple[str, ...]]:
        """Completions of ``partial`` (parameter -> object) applicable in ``state``, in a fixed order."""
        n = len(s.params)
        args: list[str | None] = [partial.get(j) for j in range(n)]
        for j, o in partial.items():
            if o not in s.types[j]:
                return
        free = [j for j in range(n) if args[j] is None]

        def holds_all_bound() -> bool:
            for positive, pred, refs in s.pre:
                if any(isinstance(r, int) and args[r] is None for r in refs):
                    continue
                if (((pred, *(args[r] if isinstance(r, int) else r for r in refs))) in state) != positive:
                    return False
            return True

        def values(j: int) -> list[str]:
            # from a positive precondition whose other arguments are bound: the state's facts
            for positive, pred, refs in s.pre:
                if not positive or j not in refs:
                    continue
                if any(isinstance(r, int) and r != j and args[r] is None for r in refs):
                    continue
                pos = [k for k, r in enumerate(refs) if r == j]
                got = set()
                for f in index.get(pred, ()):
                    vals = f[1:]
                    if len(vals) != len(refs):
                        continue
                    if all((args[r] if isinstance(r, int) else r) == vals[k]
                           for k, r in enumerate(refs) if r != j) and len({vals[k] for k in pos}) == 1:
                        got.add(vals[pos[0]])
                return sorted(got & set(s.types[j]))
            return list(s.types[j])

        def rec(k: int) -> Iterator[tuple[str, ...]]:
            if k == len(free):
                yield tuple(args)  # type: ignore[arg-type]
                return
            j = free[k]
            for v in values(j):
                args[j] = v
                if holds_all_bound():
                    yield from rec(k + 1)
            args[j] = None

        if holds_all_bound():
            yield from rec(0)


# ------------------------------------------------------------------------------------ the search


class StepJudgement(BaseModel):
    """What the step search found: ``verdict`` ``ok`` (a completion reaches the goal: validate
    ``steps``), ``invalid_plan`` (no completion does: the search was complete), ``unmappable`` (a
    step has no ground-truth action to correspond to) or ``budget`` (a bound was hit first)."""

    model_config = ConfigDict(extra="forbid")

    verdict: str
    reason: str | None = None
    steps: list[PlanStep] = Field(default_factory=list, description="the completed ground-truth plan")
    per_step: list[dict[str, Any]] = Field(default_factory=list, description="per step: filled, reordered, dropped")
    nodes: int = 0
    pruned: int = 0
    seconds: float = 0.0
    deepest: int = Field(default=0, description="steps matched on the longest path the search found")
    unmet_goals: list[str] = Field(default_factory=list)

    def describe(self, *, per_step: bool = True) -> dict[str, Any]:
        """JSON-ready summary; ``per_step``: with the steps that were changed (filled, reordered,
        arguments dropped, or matched by tokens/structure), each with its index."""
        out: dict[str, Any] = {"method": "steps", "verdict": self.verdict, "nodes": self.nodes, "pruned": self.pruned,
                               "seconds": round(self.seconds, 4)}
        changed = [p for p in self.per_step if p.get("filled") or p.get("reordered") or p.get("dropped")
                   or p.get("action_match") != "exact"]
        if self.per_step:
            out["steps_changed"] = f"{len(changed)}/{len(self.per_step)}"
            if per_step:
                out["per_step"] = changed[:200]
        if self.reason:
            out["reason"] = self.reason
        return out


def step_action_candidates(action: str, gt_actions: list[str]) -> list[tuple[str, str]]:
    """(ground-truth action, 'exact'|'tokens'|'structure'), best first: normalised equal names,
    then names sharing words (one contains the other's), else every action (the state decides)."""
    exact, scored = action_candidates(action, gt_actions)
    out = [(g, "exact") for g in exact] + [(g, "tokens") for g, _ in scored]
    return out or [(g, "structure") for g in sorted(gt_actions)]


def _placed(orders: list[tuple[int | None, ...]]) -> int:
    return sum(x is not None for x in orders[0]) if orders else 0


class _Search:
    def __init__(self, model: GroundModel, steps: list[PlanStep], objmap: dict[str, str], dropped: set[str],
                 nodes: int, seconds: float) -> None:
        self.model = model
        self.gen = steps
        self.objmap = objmap
        self.dropped = dropped
        self.max_nodes = nodes
        self.deadline = time.perf_counter() + seconds
        self.nodes = self.pruned = 0
        self.seen: set[tuple[int, frozenset[Fact]]] = set()
        self.budget = False
        self.truncated = False
        self.best_depth = -1
        self.best_state: frozenset[Fact] | None = None
        self.path: list[tuple[str, tuple[str, ...], dict[str, Any]]] = []
        self.found: list[tuple[str, tuple[str, ...], dict[str, Any]]] | None = None
        self._assign_cache: dict[tuple, list[tuple[int | None, ...]]] = {}
        self.actions = {s.action: step_action_candidates(s.action, sorted(model.schemas)) for s in steps}

    def _assignments(self, s: _Schema, objs: list[str]) -> list[tuple[int | None, ...]]:
        """Injective type-fitting assignments of the step's objects to ``s``'s parameters that
        place the most objects, best first (mapping's order: fewest inversions, fewest moved)."""
        allowed = [frozenset(i for i, o in enumerate(objs) if o in s.types[j]) for j in range(len(s.params))]
        key = (id(s), len(objs), tuple(allowed))
        got = self._assign_cache.get(key)
        if got is None:
            every = assignments(len(objs), len(s.params), [set(a) for a in allowed])
            most = max((sum(x is not None for x in o) for o in every), default=0)
            got = self._assign_cache[key] = [o for o in every if sum(x is not None for x in o) == most]
        return got

    def candidates(self, i: int, state: frozenset[Fact]) -> Iterator[tuple[_Schema, tuple[str, ...], dict[str, Any]]]:
        step = self.gen[i]
        kept = [a for a in step.args if a not in self.dropped]
        objs = [self.objmap[a] for a in kept]
        index: dict[str, list[Fact]] = {}
        for f in state:
            index.setdefault(f[0], []).append(f)
        done: set[tuple[str, tuple[str, ...]]] = set()
        options = [(g, how, s, self._assignments(s, objs)) for g, how in self.actions[step.action]
                   for s in self.model.schemas[g]]
        # per kind of match (exact, tokens, structure), only the actions that place the most of the
        # step's objects: an argument is dropped only when no such action has a place for it
        most: dict[str, int] = {}
        for _, how, _, orders in options:
            most[how] = max(most.get(how, 0), _placed(orders))
        options = [o for o in options if _placed(o[3]) == most[o[1]]]
        if options and options[0][1] == "structure":  # no name matches: the fewest parameters filled first
            options.sort(key=lambda o: len(o[2].params) - _placed(o[3]))
        for g, how, s, orders in options:
            for order in orders:
                partial = {j: objs[x] for j, x in enumerate(order) if x is not None}
                for n, args in enumerate(self.model.groundings(s, partial, state, index)):
                    if n >= _MAX_FILLS:
                        self.truncated = True  # more completions than tried: a failure is not a proof
                        break
                    if (g, args) in done:
                        continue
                    done.add((g, args))
                    used = {x for x in order if x is not None}
                    info = {"action_match": how,
                            "filled": {s.params[j]: args[j] for j, x in enumerate(order) if x is None},
                            "reordered": [x for x in order if x is not None] != sorted(used),
                            "dropped": [kept[k] for k in range(len(kept)) if k not in used]
                                       + [a for a in step.args if a in self.dropped]}
                    yield s, args, info

    def run(self) -> None:
        """Depth-first, iteratively (plans of thousands of steps need no deep recursion)."""
        init = self.model.init
        self.best_depth, self.best_state = 0, init
        if not self.gen:
            if not self.model.goal_unmet(init):
                self.found = []
            return
        iters = [self.candidates(0, init)]
        states = [init]
        while iters:
            i = len(iters) - 1
            nxt_step = next(iters[-1], None)
            if nxt_step is None:
                iters.pop()
                states.pop()
                if self.path:
                    self.path.pop()
                continue
            if self.nodes >= self.max_nodes or time.perf_counter() > self.deadline:
                self.budget = True
                return
            s, args, info = nxt_step
            self.nodes += 1
            nxt = self.model.apply(s, args, states[-1])
            key = (i + 1, nxt)
            if key in self.seen:
                self.pruned += 1
                continue
            self.seen.add(key)
            if i + 1 > self.best_depth:
                self.best_depth, self.best_state = i + 1, nxt
            if i + 1 == len(self.gen):
                if not self.model.goal_unmet(nxt):
                    self.found = [*self.path, (s.name, args, info)]
                    return
                continue
            self.path.append((s.name, args, info))
            iters.append(self.candidates(i + 1, nxt))
            states.append(nxt)


def correspond(model: GroundModel, steps: list[PlanStep], objmap: dict[str, str], *,
               dropped: set[str] | None = None, nodes: int = STEP_NODES,
               seconds: float = STEP_SECONDS) -> StepJudgement:
    """Match ``steps`` (generated names) step by step onto ground-truth steps (see the module
    docstring). ``objmap``: generated object -> ground-truth object (by name or structure);
    ``dropped``: generated objects that have no ground-truth counterpart (left out)."""
    t0 = time.perf_counter()
    dropped = set(dropped or ())
    missing = sorted({a for s in steps for a in s.args if a not in objmap and a not in dropped})
    if missing:
        return StepJudgement(verdict="unmappable",
                             reason=f"plan object(s) with no ground-truth object: {', '.join(missing[:6])}")
    search = _Search(model, steps, objmap, dropped, nodes, seconds)
    search.run()
    base = {"nodes": search.nodes, "pruned": search.pruned, "seconds": time.perf_counter() - t0,
            "deepest": max(search.best_depth, 0)}
    if search.found is not None:
        out, per = [], []
        for k, (name, args, info) in enumerate(search.found):
            out.append(PlanStep(index=k, action=name, args=list(args)))
            per.append({"step": k, "generated": steps[k].text(), "ground_truth": out[-1].text(), **info})
        return StepJudgement(verdict="ok", steps=out, per_step=per, **base)
    if search.budget:
        return StepJudgement(verdict="budget", reason=f"the step search hit its bound ({search.nodes} nodes, "
                                                      f"{base['seconds']:.2f} s) before deciding", **base)
    if search.truncated:
        return StepJudgement(verdict="budget", reason=f"a step had more than {_MAX_FILLS} completions in one state "
                                                      "and only those were tried: not decided", **base)
    d = search.best_depth
    if d == len(steps):
        unmet = model.goal_unmet(search.best_state or model.init)
        return StepJudgement(verdict="invalid_plan", unmet_goals=unmet[:20],
                             reason="every completion of the plan ends with ground-truth goals unmet, e.g. "
                                    + ", ".join(unmet[:3]), **base)
    return StepJudgement(verdict="invalid_plan",
                         reason=f"step {d} ({steps[d].text()}) corresponds to no ground-truth step applicable after "
                                f"any completion of the steps before it", **base)
