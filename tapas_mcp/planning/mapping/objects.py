"""Objects by structure: unnamed objects of a generated problem assigned to ground-truth objects by facts.

When some plan objects match no ground-truth name (a model names the objects the text leaves
unnamed itself, ``flat1``/``intact1``/``hub1``; ``robot1_left``), the generated problem's
initial-state and goal facts (:class:`~tapas_mcp.planning.mapping.info.ProblemFacts`) are matched
to the ground truth's. Each generated predicate is mapped onto a ground-truth predicate with an
argument order (name, types and the facts' support decide); then the unnamed objects get a
type-consistent, injective assignment to the unused ground-truth objects that maximises the
number of generated facts that, renamed, are ground-truth facts (constraint propagation plus a
bounded branch-and-bound search; :data:`SEARCH_NODES`). Symmetric objects (nine identical hubs)
are told apart by those plan-independent facts first, then by the names' shared digits/words,
then by name order, so the choice is deterministic. A generated object that has no ground-truth
counterpart and is the only one of a type the ground truth lacks (the one ``rover`` of every
action, a ``robot`` in a one-robot domain) is *dropped* (:func:`drops`).
"""

from __future__ import annotations

import itertools
import time
from typing import Any

from tapas_mcp.planning.mapping.info import GroundTruthInfo, ProblemFacts
from tapas_mcp.planning.mapping.names import affinity, type_matches, words
from tapas_mcp.vocab import normalise

__all__ = ["SEARCH_BRANCH", "SEARCH_NODES", "Structure", "drops"]

#: node budget of the structural object search (then the best assignment found so far is used)
SEARCH_NODES = 20_000
#: values tried per object in the search, best first (the rest only when these run out)
SEARCH_BRANCH = 3
_SEARCH_S = 0.5


class _Fact:
    __slots__ = ("section", "pred", "gen", "slots", "vars")

    def __init__(self, section: str, pred: str, gen: list[str]) -> None:
        self.section = section
        self.pred = pred  # generated predicate key "name/arity"
        self.gen = gen  # generated argument names (after drops)
        self.slots: list[tuple[str, str | None]] = []  # per GT position: ("fixed", gt) | ("var", v) | ("wild", None)
        self.vars: tuple[str, ...] = ()


class Structure:
    """Object assignment by facts (see the module docstring)."""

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
            hit = type_matches(t, gt_types)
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
                nq, ng = normalise(q), normalise(name)
                mine, theirs = words(name), words(q)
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
                r = memo[(v, g)] = (distance(v, g), -affinity(v, self.low[g]))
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


def drops(names: set[str], missing: list[str], gen: ProblemFacts, gt: GroundTruthInfo) -> dict[str, str]:
    """Generated objects with no ground-truth counterpart that are the only one of a type the
    ground truth lacks: they are left out of the plan (and of the facts)."""
    gt_types = set(gt.parents) | set(gt.objects.values()) | {"object"}
    out = {}
    for n in missing:
        t = gen.objects.get(n.lower())
        if t is None or t == "object":
            continue
        same = [o for o, ty in gen.objects.items() if ty == t]
        if len(same) == 1 and type_matches(t, gt_types) is None:
            out[n] = f"the only object of type {t!r}, a type the ground truth does not have: dropped"
    return out
