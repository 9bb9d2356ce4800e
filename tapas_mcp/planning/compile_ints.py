"""Bounded integers compiled to a classical problem (so Fast Downward can solve numeric models).

A model that keeps levels as integers (termes' ``height(p)`` with ``+1``/``-1`` effects and
comparisons between neighbours) is numeric, and Fast Downward refuses numeric problems. When every
numeric fluent is an integer with a finite range, :func:`compile_bounded_ints` rewrites the problem
(in the style of UP's ``engines/compilers``) into one without numbers:

* one *level* object per value that some fluent can take (a new user type), and for each numeric
  fluent ``f(x..)`` a boolean fluent ``f_is(x.., v)``: ``f(p) = 3`` becomes ``f_is(p, <level 3>)``;
* in each action, every numeric fluent term it reads or writes becomes an extra parameter ``?v`` of
  the level type with the precondition ``f_is(x.., ?v)`` (its value in the state before the action);
* each comparison (``=``, ``<``, ``<=``, ``>``, ``>=``, anywhere inside and/or/not/quantifiers)
  becomes a *static* relation over those parameters, whose true tuples are enumerated in the initial
  state (``height(to) <= height(from) + 1`` -> ``rel(?v_to, ?v_from)``); Fast Downward's grounding
  keeps only the tuples that exist, so grounding stays small;
* an effect ``f(x) += 1`` (or ``-=``, ``:=`` a constant or an expression over bounded fluents) gets a
  parameter ``?n`` for the new value, a static relation between old and new values (a successor
  relation for ``+1``) and the effects ``not f_is(x, ?v)``, ``f_is(x, ?n)``;
* goals are rewritten the same way (``height(p3) = 2`` -> ``height_is(p3, <level 2>)``).

Ranges are known only when they are sound: the fluent's declared bounds (``IntType(lo, hi)``), or an
interval analysis to a fixpoint from the initial values: an assignment contributes its value's range,
an increment or decrement contributes the old value's range shifted, where the old value's range is
narrowed by the action's top-level preconditions on the same term (``height(p) < 4``,
``height(p) = height(r)``, ``battery(r) >= 1``). A fluent whose range keeps growing (a counter with
no bound) is not compiled; neither are real values, conditional or quantified numeric effects,
numeric action parameters, metrics over numeric fluents, or temporal problems. Those problems are
left as they are, with the reason (:attr:`IntCompilation.reason`).

The compiled problem has the same reachable states as the original (a state's values are the
``f_is`` atoms), so a plan of the compiled problem, mapped back with
:meth:`IntCompilation.map_back_action_instance` (the original action with the original
parameters: the level parameters are dropped), is a plan of the original, and a proof that the
compiled problem is unsolvable is one for the original. The solver still validates every mapped-back
plan against the original problem.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Iterable

from tapas_mcp.planning import numeric as num
from tapas_mcp.planning.numeric import NotCompilable
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap

__all__ = ["COMPILATION", "MAX_VALUES", "MAX_TUPLES", "IntCompilation", "compile_bounded_ints"]

log = logging.getLogger("tapas_mcp.planning.compile_ints")

#: the name of this compilation in solve results (``SolveResult.compiled``)
COMPILATION = "bounded-integers"
#: a fluent may take at most this many values (levels), or the problem is not compiled
MAX_VALUES = 256
#: at most this many static facts (relation tuples) in the compiled problem
MAX_TUPLES = 200_000



@dataclass(frozen=True)
class IntCompilation:
    """The outcome of :func:`compile_bounded_ints` (a rewrite's result, like UP's ``CompilerResult``).

    ``problem`` is the compiled classical problem (``None`` when the compilation does not apply, then
    ``reason`` says why); ``bounds`` maps each numeric fluent to its range; ``notes`` describe what
    was done; ``impossible_goals`` name goal comparisons outside the ranges (no plan can exist);
    :meth:`map_back_action_instance` maps an action instance of the compiled problem to the original's
    (the caller maps a plan back with :meth:`map_back_plan` before reporting it).
    """

    original: Any
    problem: Any | None = None
    reason: str | None = None
    bounds: dict[str, tuple[int, int]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    impossible_goals: list[str] = field(default_factory=list)
    _back: dict[Any, tuple[Any, int]] = field(default_factory=dict, repr=False)

    @property
    def compiled(self) -> bool:
        return self.problem is not None

    def map_back_action_instance(self, ai: Any) -> Any:
        """Compiled action instance -> the original action with its original parameters."""
        from unified_planning.plans import ActionInstance  # UP: on first use (heavy)

        action, n = self._back[ai.action]
        return ActionInstance(action, tuple(ai.actual_parameters[:n]))

    def map_back_plan(self, plan: Any) -> Any:
        """A sequential plan of the compiled problem -> the same plan for the original problem."""
        return plan.replace_action_instances(self.map_back_action_instance)

    def summary(self) -> str:
        """One line for solve results: what was compiled, or why not."""
        if not self.compiled:
            return f"bounded-integer compilation not applied: {self.reason}"
        return f"numeric fluents compiled to levels ({COMPILATION}): {self.ranges()}; {'; '.join(self.notes)}"

    def ranges(self) -> str:
        """``height in 0..4, max-height in 4..4``."""
        return ", ".join(f"{f} in {lo}..{hi}" for f, (lo, hi) in self.bounds.items())


def compile_bounded_ints(problem: Any, names: NameMap = NO_NAMES) -> IntCompilation:
    """Compile ``problem`` (see the module docstring); never raises for an unsupported problem.
    ``names`` (the reader's map back, ``load_pddl(...).names``) puts the user's names in reasons and notes."""
    try:
        return _Compiler(problem, names).run()
    except NotCompilable as exc:
        return IntCompilation(original=problem, reason=str(exc))
    except Exception as exc:  # a bug or a UP corner case: the problem stays as it is
        log.warning("bounded-integer compilation failed: %r", exc)
        return IntCompilation(original=problem, reason=f"the compilation failed ({type(exc).__name__}: {exc})")


# ------------------------------------------------------------------------------------- compiler
class _Compiler:
    def __init__(self, problem: Any, names: NameMap = NO_NAMES):
        self.p = problem
        self.env = problem.environment
        self.em = self.env.expression_manager
        self.tc = self.env.type_checker
        self.numeric = [f for f in problem.fluents if f.type.is_int_type() or f.type.is_real_type()]
        self.nset = set(self.numeric)

        self.names = names
        self.used = {*(t.name for t in problem.user_types), *(f.name for f in problem.fluents),
                     *(o.name for o in problem.all_objects), *(a.name for a in problem.actions)}
        self.tuples = 0

    # -- helpers
    def is_term(self, node: Any) -> bool:
        return node.is_fluent_exp() and node.fluent() in self.nset

    def is_numeric(self, node: Any) -> bool:
        t = self.tc.get_type(node)
        return t.is_int_type() or t.is_real_type()

    def terms(self, node: Any) -> list[Any]:
        out: list[Any] = []
        stack = [node]
        while stack:
            n = stack.pop()
            if self.is_term(n):
                if n not in out:
                    out.append(n)
            else:
                stack.extend(reversed(n.args))
        return out

    def comparisons(self, node: Any) -> list[Any]:
        out: list[Any] = []
        stack = [node]
        while stack:
            n = stack.pop()
            if num.is_comparison(n, self.is_numeric):
                if n not in out:
                    out.append(n)
            elif n.is_fluent_exp() and n.fluent() in self.nset:
                raise NotCompilable(f"numeric fluent {n} is used outside a comparison")
            else:
                stack.extend(reversed(n.args))
        return out

    def fresh(self, base: str) -> str:
        name, i = base, 1
        while name in self.used:
            i += 1
            name = f"{base}_{i}"
        self.used.add(name)
        return name

    def show(self, text: Any) -> str:
        return self.names.display(str(text))

    # -- checks
    def check(self) -> None:
        p = self.p
        from unified_planning.model import InstantaneousAction, Problem  # UP: on first use (heavy)

        if not self.numeric:
            raise NotCompilable("the problem has no numeric fluents")
        if not isinstance(p, Problem):
            raise NotCompilable(f"{type(p).__name__} problems are not compiled")
        kind = p.kind
        temporal = {"CONTINUOUS_TIME", "DISCRETE_TIME", "TIMED_EFFECTS", "TIMED_GOALS"} & set(kind.features)
        if temporal:
            raise NotCompilable("temporal problems are not compiled (" + ", ".join(sorted(temporal)) + ")")
        if getattr(p, "trajectory_constraints", None):
            raise NotCompilable("trajectory constraints are not compiled")
        for f in p.fluents:
            if f.type.is_user_type():
                raise NotCompilable(f"object-valued fluent {f.name} is not compiled")
            if any(not s.type.is_user_type() for s in f.signature):
                raise NotCompilable(f"fluent {f.name} has a numeric or boolean parameter")
        for a in p.actions:
            if not isinstance(a, InstantaneousAction) or a.simulated_effect is not None:
                raise NotCompilable(f"action {self.names.action(a.name)} is not an instantaneous action")
            if any(not q.type.is_user_type() for q in a.parameters):
                raise NotCompilable(f"action {self.names.action(a.name)} has a numeric or boolean parameter")
            for e in a.effects:
                if e.fluent.fluent() in self.nset:
                    if e.is_conditional() or e.is_forall():
                        raise NotCompilable(f"{self.names.action(a.name)} has a conditional or quantified numeric "
                                            f"effect on {self.show(e.fluent)}")
                    self.check_value(a, e.value)
                elif self.terms(e.value):
                    raise NotCompilable(f"{self.names.action(a.name)} assigns a numeric comparison to "
                                        f"{self.show(e.fluent)}")
        for m in p.quality_metrics:
            if type(m).__name__ == "MinimizeSequentialPlanLength":
                continue
            if type(m).__name__ == "MinimizeActionCosts":
                if any(self.terms(c) for c in m.costs.values()) or (m.default is not None and self.terms(m.default)):
                    raise NotCompilable("action costs depend on numeric fluents")
                continue
            raise NotCompilable(f"the metric {type(m).__name__} is not compiled")

    def check_value(self, a: Any, value: Any) -> None:
        stack = [value]
        while stack:
            n = stack.pop()
            if self.is_term(n):
                if any(x.is_variable_exp() for x in n.args):
                    raise NotCompilable(f"{self.names.action(a.name)}: quantified numeric term {self.show(n)}")
                continue
            c = num.const_of(n)
            if c is not None:
                if c.denominator != 1:
                    raise NotCompilable(f"{self.names.action(a.name)} uses the non-integer value {c}")
                continue
            if not (n.is_plus() or n.is_minus() or n.is_times()):
                raise NotCompilable(f"{self.names.action(a.name)}: effect value {self.show(value)} is not an "
                                    "integer expression (only + - * over constants and fluents)")
            stack.extend(n.args)

    # -- ranges
    def initial_ranges(self) -> dict[Any, list[Fraction]]:
        vals: dict[Any, set[Fraction]] = {f: set() for f in self.numeric}
        self.init_numeric: dict[Any, int] = {}
        for fe, v in self.p.initial_values.items():
            f = fe.fluent()
            if f not in self.nset:
                continue
            c = num.const_of(v)
            if c is None or c.denominator != 1:
                raise NotCompilable(f"{self.show(fe)} starts at the non-integer value {v}")
            vals[f].add(c)
            self.init_numeric[fe] = int(c)
        return {f: sorted(s) for f, s in vals.items()}

    def infer_bounds(self) -> dict[Any, tuple[int, int]]:
        init = self.initial_ranges()
        declared: dict[Any, num.Interval] = {}
        rng: dict[Any, num.Interval] = {}
        for f in self.numeric:
            lo = getattr(f.type, "lower_bound", None)
            hi = getattr(f.type, "upper_bound", None)
            declared[f] = (None if lo is None else num.integral_bound(Fraction(lo), False, False),
                           None if hi is None else num.integral_bound(Fraction(hi), True, False))
            # no ground term at all (no objects of its parameter types): the fluent never has a value
            rng[f] = (init[f][0], init[f][-1]) if init[f] else (Fraction(0), Fraction(0))
        effects = []
        for a in self.p.actions:
            pre = num.conjuncts(a.preconditions)
            for e in a.effects:
                if e.fluent.fluent() in self.nset:
                    effects.append((a, e, pre))
        for _ in range(MAX_VALUES + 2):
            changed = False
            for a, e, pre in effects:
                f = e.fluent.fluent()
                new = self.effect_interval(e, pre, rng)
                dlo, dhi = declared[f]
                new = (new[0] if dlo is None or (new[0] is not None and new[0] >= dlo) else dlo,
                       new[1] if dhi is None or (new[1] is not None and new[1] <= dhi) else dhi)
                old = rng[f]
                merged = (None if old[0] is None or new[0] is None else min(old[0], new[0]),
                          None if old[1] is None or new[1] is None else max(old[1], new[1]))
                if merged != old:
                    changed = True
                    rng[f] = merged
                    if None in merged or merged[1] - merged[0] + 1 > MAX_VALUES:  # type: ignore[operator]
                        raise NotCompilable(self.unbounded(a, e, merged))
            if not changed:
                break
        else:  # pragma: no cover - the width check above fires first
            raise NotCompilable("the ranges of the numeric fluents did not settle")
        out = {}
        for f in self.numeric:
            lo, hi = rng[f]
            if lo is None or hi is None:
                raise NotCompilable(f"{f.name} has no initial value and no declared bounds")
            out[f] = (int(lo), int(hi))
        return out

    def unbounded(self, a: Any, e: Any, merged: num.Interval) -> str:
        verb = {"INCREASE": "increases", "DECREASE": "decreases"}.get(e.kind.name, "assigns")
        side = "above" if (e.kind.name == "INCREASE") else "below" if e.kind.name == "DECREASE" else "either side"
        what = (f"its range grows past {MAX_VALUES} values" if None not in merged else "no finite range")
        return (f"{e.fluent.fluent().name} is not known to be bounded ({what}): {self.names.action(a.name)} {verb} "
                f"{self.show(e.fluent)} by {self.show(e.value)} and no precondition of {self.names.action(a.name)} "
                f"keeps it bounded from {side} by a constant or a bounded fluent (declare IntType(lo, hi) or add a "
                f"precondition such as {self.show(e.fluent)} < K)")

    def guard(self, term: Any, pre: list[Any], rng: dict[Any, num.Interval]) -> num.Interval:
        """The range of ``term`` allowed by the top-level preconditions ``pre``."""
        lo, hi = rng[term.fluent()]

        def term_range(t: Any) -> num.Interval:
            return rng[t.fluent()]

        for c in pre:
            if not num.is_comparison(c, self.is_numeric):
                continue
            left, right = (num.linear(x, self.is_term) for x in c.args)
            if left is None or right is None:
                continue
            coefs = dict(left[0])
            for t, v in right[0].items():
                coefs[t] = coefs.get(t, Fraction(0)) - v
            k = coefs.pop(term, Fraction(0))
            if not k:
                continue
            const = left[1] - right[1]
            rest = num.interval_of_linear(coefs, const, term_range)  # c*term + rest (op) 0
            strict = c.is_lt()
            bounds: list[tuple[bool, Fraction]] = []  # (upper?, value)
            if rest[0] is not None:
                bounds.append((k > 0, -rest[0] / k))
            if c.is_equals() and rest[1] is not None:
                bounds.append((k < 0, -rest[1] / k))
            for upper, x in bounds:
                b = num.integral_bound(x, upper, strict)
                if upper:
                    hi = b if hi is None else min(hi, b)
                else:
                    lo = b if lo is None else max(lo, b)
        return lo, hi

    def effect_interval(self, e: Any, pre: list[Any], rng: dict[Any, num.Interval]) -> num.Interval:
        def ranges(t: Any) -> num.Interval:
            return self.guard(t, pre, rng)

        value = num.interval(e.value, ranges, self.is_term)
        if e.kind.name == "ASSIGN":
            return value
        return num.iv_add(ranges(e.fluent), value, 1 if e.kind.name == "INCREASE" else -1)

    # -- rewriting
    def run(self) -> IntCompilation:
        self.check()
        bounds = self.infer_bounds()
        self.bounds = bounds
        values = sorted({v for lo, hi in bounds.values() for v in range(lo, hi + 1)})
        from unified_planning.model import Fluent, Object, Parameter, Problem  # UP: on first use (heavy)

        p = self.p
        tm = self.env.type_manager
        self.level_type = tm.UserType(self.fresh("level"))
        self.level: dict[int, Any] = {v: Object(self.fresh(f"lv{v}" if v >= 0 else f"lv_m{-v}"), self.level_type,
                                                self.env) for v in values}
        new = Problem(f"{p.name}_{COMPILATION.replace('-', '_')}", self.env)
        self.new = new
        self.is_fluent: dict[Any, Any] = {}
        for f in p.fluents:
            if f in self.nset:
                sig = [*f.signature]
                sig.append(Parameter(self.fresh_param("v", [s.name for s in f.signature]), self.level_type, self.env))
                nf = Fluent(self.fresh(f"{f.name}_is"), tm.BoolType(), sig, self.env)
                self.is_fluent[f] = nf
                new.add_fluent(nf, default_initial_value=False)
            else:
                new.add_fluent(f, default_initial_value=p.fluents_defaults.get(f))
        self.relations: dict[Any, Any] = {}
        self.false: Any = None
        for o in p.all_objects:
            new.add_object(o)
        new.add_objects(self.level.values())
        back: dict[Any, tuple[Any, int]] = {}
        amap: dict[Any, Any] = {}
        for a in p.actions:
            na = self.action(a)
            new.add_action(na)
            back[na] = (a, len(a.parameters))
            amap[a] = na
        for fe, v in self.init_numeric.items():
            new.set_initial_value(self.is_fluent[fe.fluent()](*fe.args, self.level[v]), True)
        for fe, v in p.explicit_initial_values.items():
            if fe.fluent() not in self.nset:
                new.set_initial_value(fe, v)
        never = self.impossible_goals()
        for g in p.goals:
            new.add_goal(self.rewrite(g, {}))
        self.metrics(new, amap)
        if self.tuples > MAX_TUPLES:
            raise NotCompilable(f"the compiled problem would need {self.tuples} static facts (limit {MAX_TUPLES})")
        left = {"INT_FLUENTS", "REAL_FLUENTS", "NUMERIC_FLUENTS"} & set(new.kind.features)
        if left:  # a numeric expression the rewrite missed: do not hand a half-compiled problem on
            raise NotCompilable("numeric expressions are left after the rewrite (" + ", ".join(sorted(left)) + ")")
        named = {f.name: b for f, b in bounds.items()}
        notes = [f"{len(values)} level objects of type {self.level_type.name}, "
                 f"{len(self.relations)} static relations ({self.tuples} facts)"]
        return IntCompilation(original=p, problem=new, bounds=named, notes=notes + never, impossible_goals=never,
                              _back=back)

    def impossible_goals(self) -> list[str]:
        """Top-level goal comparisons that no value in the fluent's range satisfies."""
        out = []
        for g in num.conjuncts(self.p.goals):
            order = self.terms(g)
            if len(order) != 1 or not num.is_comparison(g, self.is_numeric) or num.variables(g):
                continue
            t = order[0]
            if not any(num.evaluate(g, {t: Fraction(v)}) is True for v in self.domain(t)):
                lo, hi = self.bounds[t.fluent()]
                out.append(f"the goal {self.show(g)} can never hold: {t.fluent().name} stays within {lo}..{hi}")
        return out

    def fresh_param(self, base: str, taken: Iterable[str]) -> str:
        taken = set(taken)
        name, i = base, 1
        while name in taken:
            i += 1
            name = f"{base}{i}"
        return name

    def metrics(self, new: Any, amap: dict[Any, Any]) -> None:
        from unified_planning.model.metrics import MinimizeActionCosts  # UP: on first use (heavy)

        for m in self.p.quality_metrics:
            if isinstance(m, MinimizeActionCosts):
                costs = {amap[a]: c for a, c in m.costs.items() if a in amap}
                new.add_quality_metric(MinimizeActionCosts(costs, default=m.default, environment=self.env))
            else:
                new.add_quality_metric(m)

    def constant(self, value: bool) -> Any:
        """True/false as a formula over a nullary fluent that is always false (UP's PDDL writer
        cannot write the constants)."""
        if self.false is None:
            self.false = self.env.expression_manager.FluentExp(self.relation(("false",), 0, [], "num_false"))
        return self.false if not value else self.env.expression_manager.Not(self.false)

    def relation(self, key: Any, arity: int, tuples: list[tuple[int, ...]], base: str = "num_rel") -> Any:
        """The static relation ``key`` over ``arity`` levels (created once, its tuples set true)."""
        from unified_planning.model import Fluent, Parameter  # UP: on first use (heavy)

        if key in self.relations:
            return self.relations[key]
        sig = [Parameter(f"l{i}", self.level_type, self.env) for i in range(arity)]
        rel = Fluent(self.fresh(base), self.env.type_manager.BoolType(), sig, self.env)
        self.new.add_fluent(rel, default_initial_value=False)
        for t in tuples:
            self.new.set_initial_value(rel(*(self.level[v] for v in t)), True)
        self.tuples += len(tuples)
        if self.tuples > MAX_TUPLES:
            raise NotCompilable(f"the compiled problem would need more than {MAX_TUPLES} static facts")
        self.relations[key] = rel
        return rel

    def domain(self, term: Any) -> range:
        lo, hi = self.bounds[term.fluent()]
        return range(lo, hi + 1)

    def shape(self, node: Any, order: list[Any]) -> str:
        """A structural key of ``node`` with its fluent terms numbered in ``order``."""
        if self.is_term(node):
            return f"x{order.index(node)}:{node.fluent().name}"
        c = num.const_of(node)
        if c is not None:
            return str(c)
        return f"({node.node_type.name} " + " ".join(self.shape(a, order) for a in node.args) + ")"

    def comparison_relation(self, cmp: Any, order: list[Any]) -> Any:
        doms = [self.domain(t) for t in order]
        size = math.prod(len(d) for d in doms)
        if size > MAX_TUPLES:
            raise NotCompilable(f"the comparison {self.show(cmp)} relates {len(order)} fluents ({size} value "
                                "combinations)")
        tuples = [vals for vals in itertools.product(*doms)
                  if num.evaluate(cmp, {t: Fraction(v) for t, v in zip(order, vals)}) is True]
        return self.relation(("cmp", self.shape(cmp, order)), len(order), tuples)

    def rewrite(self, cond: Any, lifted: dict[Any, Any]) -> Any:
        """``cond`` with each numeric comparison replaced (see the module docstring). ``lifted`` maps
        the action-level numeric terms to their level parameters."""
        em = self.em
        subst = {}
        for cmp in self.comparisons(cond):
            order = self.terms(cmp)
            if not order:
                subst[cmp] = self.constant(num.evaluate(cmp, {}) is True)
                continue
            if all(t in lifted for t in order):
                subst[cmp] = self.comparison_relation(cmp, order)(*(lifted[t] for t in order))
                continue
            if len(order) == 1:
                t = order[0]
                ok = [v for v in self.domain(t) if num.evaluate(cmp, {t: Fraction(v)}) is True]
                atoms = [self.is_fluent[t.fluent()](*t.args, self.level[v]) for v in ok]
                subst[cmp] = em.Or(*atoms) if atoms else self.constant(False)
                continue
            from unified_planning.model import Variable  # UP: on first use (heavy)

            taken = num.variables(cond)
            variables, args, atoms = [], [], []
            for i, t in enumerate(order):
                if t in lifted:
                    args.append(lifted[t])
                    continue
                var = Variable(self.fresh_param(f"lvv{i}", taken), self.level_type, self.env)
                taken.add(var.name)
                variables.append(var)
                args.append(em.VariableExp(var))
                atoms.append(self.is_fluent[t.fluent()](*t.args, em.VariableExp(var)))
            body = em.And(*atoms, self.comparison_relation(cmp, order)(*args))
            subst[cmp] = em.Exists(body, *variables)
        return num.replace(cond, subst, em) if subst else cond

    def action(self, a: Any) -> Any:
        from unified_planning.model import Effect, InstantaneousAction  # UP: on first use (heavy)

        em = self.em
        taken = [q.name for q in a.parameters]
        terms: list[Any] = []
        for c in a.preconditions:
            terms += [t for t in self.terms(c) if not num.variables(t) and t not in terms]
        effects = list(a.effects)
        for e in effects:
            for x in [e.fluent] if e.fluent.fluent() in self.nset else []:
                terms += [t for t in [x, *self.terms(e.value)] if t not in terms]
            if e.is_conditional():
                terms += [t for t in self.terms(e.condition)
                          if not num.variables(t) and t not in terms]
        params = OrderedDict((q.name, q.type) for q in a.parameters)
        names: dict[Any, str] = {}
        for i, t in enumerate(terms):
            names[t] = self.fresh_param(f"v{i}_{t.fluent().name}".replace("-", "_"), taken)
            taken.append(names[t])
            params[names[t]] = self.level_type
        numeric_effects = [e for e in effects if e.fluent.fluent() in self.nset]
        new_names: dict[Any, str] = {}
        for e in numeric_effects:
            if e.fluent in new_names:
                raise NotCompilable(f"{self.names.action(a.name)} has two effects on {self.show(e.fluent)}")
            new_names[e.fluent] = self.fresh_param(f"n_{e.fluent.fluent().name}".replace("-", "_"), taken)
            taken.append(new_names[e.fluent])
            params[new_names[e.fluent]] = self.level_type
        # the compiled problem holds none of the original actions, so each keeps its name
        na = InstantaneousAction(a.name, params, self.env)
        # the original parameters, then the level parameters (map back keeps the first len(a.parameters))
        subst_params = {em.ParameterExp(q): em.ParameterExp(na.parameter(q.name)) for q in a.parameters}
        lifted = {t.substitute(subst_params): em.ParameterExp(na.parameter(names[t])) for t in terms}
        for t in terms:
            tt = t.substitute(subst_params)
            na.add_precondition(self.is_fluent[t.fluent()](*tt.args, lifted[tt]))
        for c in a.preconditions:
            na.add_precondition(self.rewrite(c.substitute(subst_params), lifted))
        targets = [e.fluent.substitute(subst_params) for e in numeric_effects]
        for i, x in enumerate(targets):  # two updates of terms of one fluent: their arguments must differ
            for y in targets[i + 1:]:
                if x.fluent() == y.fluent():
                    diff = [em.Not(em.Equals(u, w)) for u, w in zip(x.args, y.args) if u != w]
                    na.add_precondition(em.Or(*diff) if diff else self.constant(False))
        for e in effects:
            fl = e.fluent.substitute(subst_params)
            cond = self.rewrite(e.condition.substitute(subst_params), lifted)
            if e.fluent.fluent() not in self.nset:
                na._add_effect_instance(Effect(fl, e.value.substitute(subst_params), cond, e.kind, e.forall))
                continue
            old = lifted[fl]
            nv = em.ParameterExp(na.parameter(new_names[e.fluent]))
            value = e.value.substitute(subst_params)
            order = [t for t in self.terms(value) if t != fl]
            sign = {"INCREASE": 1, "DECREASE": -1}.get(e.kind.name, 0)
            tuples = []
            dom = list(self.domain(fl))
            allowed = set(dom)
            for vals in itertools.product(*(self.domain(t) for t in order)):
                env = {t: Fraction(v) for t, v in zip(order, vals)}
                for ov in dom if sign or fl in self.terms(value) else [None]:
                    if ov is not None:
                        env[fl] = Fraction(ov)
                    val = num.evaluate(value, env)
                    res = (ov + val) if sign > 0 else (ov - val) if sign < 0 else val
                    if res is not None and res.denominator == 1 and int(res) in allowed:
                        tuples.append((*vals, *([] if ov is None else [ov]), int(res)))
            uses_old = bool(sign) or fl in self.terms(value)
            key = ("eff", sign, e.fluent.fluent().name, self.shape(value, order + ([fl] if uses_old else [])),
                   len(order), uses_old)
            base = "num_update"
            step = num.const_of(value)
            if sign and step is not None:  # a constant increment: a successor relation (named so for +1/-1)
                key = ("step", sign * step, e.fluent.fluent().name)
                base = {1: "succ", -1: "pred"}.get(sign * step, "num_step")
            rel = self.relation(key, len(order) + uses_old + 1, tuples, base)
            rel_args = [lifted[t] for t in order] + ([old] if uses_old else []) + [nv]
            na.add_precondition(rel(*rel_args))
            isf = self.is_fluent[fl.fluent()]
            # when the new level is the old one (an assignment of the current value) the atom is
            # deleted and added: PDDL applies deletes first, so it stays true (Fast Downward does
            # so too; no conditional effect, which LM-cut would refuse)
            na.add_effect(isf(*fl.args, old), False)
            na.add_effect(isf(*fl.args, nv), True)
        return na
