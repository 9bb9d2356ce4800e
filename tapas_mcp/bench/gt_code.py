"""Ground-truth PDDL -> UP Python code (the three parts of docs/CONTRACTS.md).

Why: ``bench llmp --gt-domain`` gives the agents the *ground-truth* domain instead of a generated
one, and the agents work on UP code, so the PDDL domain must become UP code that passes the
sandbox gate and builds. unified-planning 1.3 has PDDL/ANML readers and writers but no Python
code writer, so this module writes one: the PDDL is read with our own reader + normaliser
(:func:`tapas_mcp.planning.pddl_io.load_pddl`: storage's ``either``, floortile's and tyreworld's
name clashes, tyreworld's undeclared constants) and the UP problem is walked back into code.

The same walker turns a ground-truth *problem* into initial-state and goal code; the scripted
smoke tests use those as stand-ins for LLM replies (mechanics, not capability).

Only the ground-truth files of the benchmark go through here (trusted data), parsed in this
process. The generated code is still gated and built in the sandbox like any other code.

Names: UP names keep the (normalised) PDDL names; Python variables get a kind prefix
(``T_`` types, ``f_`` fluents, ``a_`` actions, ``o_`` objects, ``p_`` parameters, ``v_``
quantified variables) so no PDDL name can collide with a Python keyword, a UP shortcut or a name
the gate forbids.
"""

from __future__ import annotations

import keyword
import re
from dataclasses import dataclass
from typing import Any

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl_io import load_pddl

__all__ = ["GroundTruthCode", "domain_code", "ground_truth_code", "problem_code"]

_HEADER = "from unified_planning.shortcuts import *\n"


@dataclass(frozen=True)
class GroundTruthCode:
    """The three code parts of one ground-truth domain + problem."""

    domain: str
    initial_state: str
    goal: str


class _Names:
    """PDDL name -> Python identifier, per kind, collision-free."""

    def __init__(self) -> None:
        self._by_key: dict[tuple[str, str], str] = {}
        self._used: set[str] = set()

    def var(self, prefix: str, name: str) -> str:
        key = (prefix, name)
        if key in self._by_key:
            return self._by_key[key]
        base = prefix + re.sub(r"\W", "_", name)
        if keyword.iskeyword(base):  # pragma: no cover - prefixes make this impossible
            base += "_"
        cand, n = base, 2
        while cand in self._used:
            cand, n = f"{base}_{n}", n + 1
        self._used.add(cand)
        self._by_key[key] = cand
        return cand


def _type_ref(t: Any, names: _Names) -> str:
    if t.is_bool_type():
        return "BoolType()"
    if t.is_int_type():
        lo, hi = t.lower_bound, t.upper_bound
        return "IntType()" if lo is None and hi is None else f"IntType({lo!r}, {hi!r})"
    if t.is_real_type():
        lo, hi = t.lower_bound, t.upper_bound
        return "RealType()" if lo is None and hi is None else f"RealType({lo!r}, {hi!r})"
    if t.is_user_type():
        return names.var("T_", t.name)
    raise PDDLError(f"cannot write UP code for type {t}")


class _Expr:
    """FNode -> Python expression text (UP shortcuts)."""

    def __init__(self, names: _Names, params: dict[str, str] | None = None) -> None:
        self.names = names
        self.params = params or {}
        self.vars: dict[str, str] = {}

    def __call__(self, node: Any) -> str:
        n = node
        if n.is_bool_constant():
            return "TRUE()" if n.bool_constant_value() else "FALSE()"
        if n.is_int_constant():
            return f"Int({n.int_constant_value()!r})"
        if n.is_real_constant():
            v = n.real_constant_value()
            return f"Real(Fraction({v.numerator}, {v.denominator}))"
        if n.is_fluent_exp():
            f = self.names.var("f_", n.fluent().name)
            return f"{f}({', '.join(self(a) for a in n.args)})" if n.args else f"{f}()"
        if n.is_parameter_exp():
            return self.params[n.parameter().name]
        if n.is_variable_exp():
            return self.vars[n.variable().name]
        if n.is_object_exp():
            return self.names.var("o_", n.object().name)
        if n.is_and():
            return f"And({', '.join(self(a) for a in n.args)})"
        if n.is_or():
            return f"Or({', '.join(self(a) for a in n.args)})"
        if n.is_not():
            return f"Not({self(n.arg(0))})"
        if n.is_implies():
            return f"Implies({self(n.arg(0))}, {self(n.arg(1))})"
        if n.is_iff():
            return f"Iff({self(n.arg(0))}, {self(n.arg(1))})"
        if n.is_equals():
            return f"Equals({self(n.arg(0))}, {self(n.arg(1))})"
        for test, fn in (("is_lt", "LT"), ("is_le", "LE"), ("is_plus", "Plus"), ("is_minus", "Minus"),
                         ("is_times", "Times"), ("is_div", "Div")):
            if getattr(n, test)():
                return f"{fn}({', '.join(self(a) for a in n.args)})"
        if n.is_exists() or n.is_forall():
            vs = []
            for v in n.variables():
                vs.append(self.names.var("v_", v.name))
                self.vars[v.name] = vs[-1]
            body = self(n.arg(0))
            return f"{'Exists' if n.is_exists() else 'Forall'}({body}, {', '.join(vs)})"
        raise PDDLError(f"cannot write UP code for the expression {n} ({n.node_type})")


def _declare_variables(expr_nodes: list[Any], names: _Names) -> list[str]:
    """``v_x = Variable("x", T_t)`` lines for every quantified variable in the expressions."""
    lines: list[str] = []
    seen: set[str] = set()
    stack = list(expr_nodes)
    while stack:
        n = stack.pop()
        if n.is_exists() or n.is_forall():
            for v in n.variables():
                var = names.var("v_", v.name)
                if var not in seen:
                    seen.add(var)
                    lines.append(f"{var} = Variable({v.name!r}, {_type_ref(v.type, names)})")
        stack.extend(n.args)
    return lines


def _types_code(problem: Any, names: _Names) -> list[str]:
    lines = []
    done: set[str] = set()

    def emit(t: Any) -> None:
        if t.name in done:
            return
        if t.father is not None:
            emit(t.father)
        done.add(t.name)
        father = f", {names.var('T_', t.father.name)}" if t.father is not None else ""
        lines.append(f"{names.var('T_', t.name)} = UserType({t.name!r}{father})")

    for t in problem.user_types:
        emit(t)
    return lines


def domain_code(problem: Any, *, title: str = "", name: str | None = None,
                constants: set[str] | frozenset[str] | None = None) -> str:
    """The domain part (types, constants, fluents, actions, action costs) of a UP problem.

    ``constants``: the objects that belong to the domain (default: all objects of ``problem``).
    """
    names = _Names()
    out = [f"# Domain part{(': ' + title) if title else ''} (written from the ground-truth PDDL)", _HEADER]
    out += ["# Types", *_types_code(problem, names), ""]
    out.append("# Fluents")
    defaults = problem.fluents_defaults
    for f in problem.fluents:
        if all(p.name.isidentifier() and not keyword.iskeyword(p.name) and not p.name.startswith("_")
               for p in f.signature):
            sig = "".join(f", {p.name}={_type_ref(p.type, names)}" for p in f.signature)
        else:  # a parameter named like a Python keyword (e.g. ?from): the signature as a dict
            sig = ", {" + ", ".join(f"{p.name!r}: {_type_ref(p.type, names)}" for p in f.signature) + "}"
        out.append(f"{names.var('f_', f.name)} = Fluent({f.name!r}, {_type_ref(f.type, names)}{sig})")
    out.append("")
    out.append(f"problem = Problem({(name or problem.name or 'domain')!r})")
    for f in problem.fluents:
        d = defaults.get(f)
        if d is not None and d.is_bool_constant():
            default = "True" if d.bool_constant_value() else "False"
        else:
            default = _Expr(names)(d) if d is not None else ("False" if f.type.is_bool_type() else None)
        out.append(f"problem.add_fluent({names.var('f_', f.name)}"
                   + (f", default_initial_value={default}" if default is not None else "") + ")")
    consts = [o for o in problem.all_objects if constants is None or o.name in constants]
    if consts:
        out += ["", "# Constants of the domain (already added to the problem: do not add them again)"]
        for o in consts:
            out.append(f"{names.var('o_', o.name)} = Object({o.name!r}, {_type_ref(o.type, names)})")
        out.append("problem.add_objects([" + ", ".join(names.var("o_", o.name) for o in consts) + "])")
    out += ["", "# Actions"]
    for a in problem.actions:
        params = {p.name: names.var("p_", f"{a.name}_{p.name}") for p in a.parameters}
        var = names.var("a_", a.name)
        plist = ", ".join(f"{p.name!r}: {_type_ref(p.type, names)}" for p in a.parameters)
        out.append(f"{var} = InstantaneousAction({a.name!r}, {{{plist}}})" if a.parameters
                   else f"{var} = InstantaneousAction({a.name!r})")
        for p in a.parameters:
            out.append(f"{params[p.name]} = {var}.parameter({p.name!r})")
        expr = _Expr(names, params)
        nodes = list(a.preconditions) + [e.condition for e in a.effects] + [e.value for e in a.effects]
        out += _declare_variables(nodes, names)
        for c in a.preconditions:
            out.append(f"{var}.add_precondition({expr(c)})")
        for e in a.effects:
            for v in e.forall:
                expr.vars[v.name] = names.var("v_", v.name)
            fl, val = expr(e.fluent), expr(e.value)
            if e.value.is_bool_constant():
                val = "True" if e.value.bool_constant_value() else "False"
            extra = ""
            if not (e.condition.is_bool_constant() and e.condition.bool_constant_value()):
                extra += f", condition={expr(e.condition)}"
            if e.forall:
                fvars = []
                for v in e.forall:
                    fv = names.var("v_", v.name)
                    out.append(f"{fv} = Variable({v.name!r}, {_type_ref(v.type, names)})")
                    fvars.append(fv)
                extra += f", forall=[{', '.join(fvars)}]"
            method = {"ASSIGN": "add_effect", "INCREASE": "add_increase_effect",
                      "DECREASE": "add_decrease_effect"}.get(e.kind.name)
            if method is None:  # pragma: no cover - not in the benchmark
                raise PDDLError(f"cannot write UP code for the effect {e}")
            out.append(f"{var}.{method}({fl}, {val}{extra})")
        out.append(f"problem.add_action({var})")
        out.append("")
    for m in problem.quality_metrics:
        if m.is_minimize_action_costs():
            costs = ", ".join(f"{names.var('a_', a.name)}: {_Expr(names)(c)}" for a, c in m.costs.items()
                              if c is not None)
            default = f", default={_Expr(names)(m.default)}" if m.default is not None else ""
            out.append(f"problem.add_quality_metric(MinimizeActionCosts({{{costs}}}{default}))")
    return "\n".join(out).rstrip() + "\n"


def problem_code(problem: Any, constants: set[str] | frozenset[str] = frozenset()) -> tuple[str, str]:
    """(initial_state code, goal code) of a UP problem; ``constants`` are objects the domain part
    already added (not repeated)."""
    names = _Names()
    _types_code(problem, names)  # same variable names as domain_code
    for f in problem.fluents:
        names.var("f_", f.name)
    init = ["# Initial state part (written from the ground-truth PDDL problem)", "# Objects"]
    objs = [o for o in problem.all_objects if o.name not in constants]
    for o in problem.all_objects:
        if o.name in constants:
            names.var("o_", o.name)
    for o in objs:
        init.append(f"{names.var('o_', o.name)} = Object({o.name!r}, {_type_ref(o.type, names)})")
    if objs:
        init.append("problem.add_objects([" + ", ".join(names.var("o_", o.name) for o in objs) + "])")
    init += ["", "# Initial values that differ from the defaults"]
    expr = _Expr(names)
    defaults = problem.fluents_defaults
    for fl, val in problem.explicit_initial_values.items():
        d = defaults.get(fl.fluent())
        if d is not None and d == val:
            continue
        v = ("True" if val.bool_constant_value() else "False") if val.is_bool_constant() else expr(val)
        init.append(f"problem.set_initial_value({expr(fl)}, {v})")
    goal = ["# Goal part (written from the ground-truth PDDL problem)"]
    goal += _declare_variables(list(problem.goals), names)
    for g in problem.goals:
        if g.is_and():
            goal += [f"problem.add_goal({expr(a)})" for a in g.args]
        else:
            goal.append(f"problem.add_goal({expr(g)})")
    return "\n".join(init) + "\n", "\n".join(goal) + "\n"


def ground_truth_code(domain_pddl: str, problem_pddl: str | None = None, *, title: str = "",
                      name: str | None = None) -> GroundTruthCode:
    """The UP code of a ground-truth domain (and problem). Raises :class:`PDDLError`.

    A domain whose actions use undeclared constants (tyreworld) needs a problem for their types.
    """
    if problem_pddl is None:
        return GroundTruthCode(domain_code(load_pddl(domain_pddl).problem, title=title, name=name), "", "")
    # With the problem: the normaliser may move problem objects used as constants in the domain
    # (tyreworld's wrench, jack, pump) into the domain's (:constants ...); re-reading the
    # normalised domain alone gives exactly those constants.
    full = load_pddl(domain_pddl, problem_pddl)
    constants = {o.name for o in load_pddl(full.normalized.domain).problem.all_objects}
    init, goal = problem_code(full.problem, constants)
    return GroundTruthCode(domain_code(full.problem, title=title, name=name, constants=constants), init, goal)
