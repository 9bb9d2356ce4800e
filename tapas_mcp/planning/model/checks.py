"""Structural checks of a built problem (:func:`check_problem`): declared fluents/objects/types, at
least one action+fluent / object / goal depending on the stage, numeric fluents initialised, constant
true/false conditions, goal already true (warning), PDDL name clashes (warning) and a trial PDDL
export. An issue's ``part`` is where the fix belongs (the package docstring)."""

from __future__ import annotations

from typing import Any

from tapas_mcp.planning._up import quiet_env
from tapas_mcp.planning.analysis import goals_hold_initially
from tapas_mcp.planning.model.common import (
    WARNING_PREFIX,
    action_parts,
    cut_text,
    effect_exprs,
    is_numeric_type,
    is_warning,
    scan,
    type_str,
)
from tapas_mcp.planning.model.summary import to_pddl
from tapas_mcp.results import STAGES, CodeIssue, Stage

__all__ = ["check", "check_problem"]

_MAX_ISSUES_PER_CHECK = 20  # do not drown the reader: cap repeated issues of one kind
_GROUND_LIMIT = 200_000  # skip checks that need to enumerate more ground atoms than this


class _Issues:
    """Collects issues, capping repeats per key so one systematic mistake does not flood the result."""

    def __init__(self) -> None:
        self.items: list[CodeIssue] = []
        self._counts: dict[str, tuple[int, str]] = {}

    def add(self, key: str, part: Stage, message: str, hint: str | None = None, warning: bool = False) -> None:
        n = self._counts.get(key, (0, part))[0] + 1
        self._counts[key] = (n, part)
        if n > _MAX_ISSUES_PER_CHECK:
            return
        self.items.append(CodeIssue(part=part, kind="structure", hint=hint,
                                    message=(WARNING_PREFIX if warning else "") + message))

    def any_blocking(self) -> bool:
        return any(not is_warning(i) for i in self.items)

    def finish(self) -> list[CodeIssue]:
        for key, (n, part) in self._counts.items():
            if n > _MAX_ISSUES_PER_CHECK:
                self.items.append(CodeIssue(part=part, kind="structure",
                                            message=f"... and {n - _MAX_ISSUES_PER_CHECK} more issues of the kind '{key}'"))
        return self.items


def _declared_fluent(problem: Any, f: Any) -> str | None:
    """None if ``f`` is the fluent added to the problem; otherwise why not."""
    if not problem.has_fluent(f.name):
        return "not added"
    if problem.fluent(f.name) != f:
        return "different"
    return None


def _declared_object(problem: Any, o: Any) -> str | None:
    if not problem.has_object(o.name):
        return "not added"
    if problem.object(o.name) != o:
        return "different"
    return None


class _Uses:
    """Where undeclared fluents/objects are used; reported once per element."""

    def __init__(self, problem: Any) -> None:
        self.problem = problem
        self.fluents: dict[str, tuple[Any, str, list[str]]] = {}
        self.objects: dict[str, tuple[Any, str, list[str]]] = {}

    def fluent(self, f: Any, where: str) -> None:
        why = _declared_fluent(self.problem, f)
        if why:
            self.fluents.setdefault(f.name, (f, why, []))[2].append(where)

    def object(self, o: Any, where: str) -> None:
        why = _declared_object(self.problem, o)
        if why:
            self.objects.setdefault(o.name, (o, why, []))[2].append(where)

    @staticmethod
    def _where(places: list[str]) -> str:
        shown = "; ".join(places[:3])
        return shown + (f"; and {len(places) - 3} more places" if len(places) > 3 else "")

    def report(self, out: "_Issues") -> None:
        for name, (f, why, places) in self.fluents.items():
            if why == "not added":
                out.add("undeclared fluent", "domain",
                        f"the fluent '{name}' is used ({self._where(places)}) but was never added to the problem",
                        hint=f"add it in the domain part: problem.add_fluent({name}, default_initial_value=...)"
                             " (a goal or initial value can only use fluents the domain declares)")
            else:
                out.add("undeclared fluent", "domain",
                        f"a fluent '{name}' is used ({self._where(places)}) that differs from the one added to the "
                        f"problem ({self.problem.fluent(name)})",
                        hint="declare each fluent once and reuse the same Python variable everywhere")
        for name, (o, why, places) in self.objects.items():
            if why == "not added":
                out.add("undeclared object", "initial_state",
                        f"the object '{name}' is used ({self._where(places)}) but was never added to the problem",
                        hint=f"add it in the initial_state part: problem.add_object(Object('{name}', {o.type})), "
                             "or fix the name where it is used")
            else:
                out.add("undeclared object", "initial_state",
                        f"an object '{name}' of type {o.type} is used ({self._where(places)}) but the problem's object "
                        f"'{name}' has type {self.problem.object(name).type}",
                        hint="create each object once and reuse the same Python variable")


def _check_names(problem: Any, out: _Issues) -> None:
    """Names that collide once PDDL lower-cases them (UP itself rejects exact duplicates)."""
    seen: dict[str, tuple[str, str]] = {}
    groups = [("type", t.name, "domain") for t in problem.user_types]
    groups += [("fluent", f.name, "domain") for f in problem.fluents]
    groups += [("action", a.name, "domain") for a in problem.actions]
    groups += [("object", o.name, "initial_state") for o in problem.all_objects]
    for kind, name, part in groups:
        key = name.lower()
        if key in seen and seen[key] != (kind, name):
            okind, oname = seen[key]
            out.add("name clash", part,
                    f"the {kind} '{name}' and the {okind} '{oname}' have the same name in PDDL (names are case-insensitive); "
                    "the PDDL export renames one of them, so PDDL names and plans will differ from the UP names",
                    hint=f"rename the {kind} '{name}' to something distinct", warning=True)
        else:
            seen.setdefault(key, (kind, name))


def check(problem: Any, stage: Stage) -> tuple[list[CodeIssue], tuple[str, str] | None]:
    out = _Issues()
    idx = STAGES.index(stage)
    uses = _Uses(problem)

    # ---- domain ----------------------------------------------------------------------------
    if not problem.fluents:
        out.add("no fluents", "domain", "the problem has no fluents",
                hint="declare fluents, e.g. on = Fluent('on', BoolType(), x=Block, y=Block); problem.add_fluent(on, default_initial_value=False)")
    if not problem.actions:
        out.add("no actions", "domain", "the problem has no actions",
                hint="create actions with InstantaneousAction(...) and add them with problem.add_action(a)")
    known_types = set(problem.user_types)
    for a in problem.actions:
        for p in a.parameters:
            if not p.type.is_user_type():
                out.add("param type", "domain",
                        f"parameter '{p.name}' of action '{a.name}' has type {type_str(p.type)}; PDDL allows only object (UserType) parameters",
                        hint="give the parameter a UserType; put numbers into numeric fluents instead")
            elif p.type not in known_types:
                out.add("param type", "domain", f"parameter '{p.name}' of action '{a.name}' has the type '{p.type}' unknown to the problem",
                        hint="use the UserType variables declared in the domain part")
        conds, effs = action_parts(a)
        exprs = [c for _, c in conds] + [x for _, e in effs for x in effect_exprs(e)]
        fluents, objects, params = scan(exprs)
        for f in fluents:
            uses.fluent(f, f"action '{a.name}'")
        own = set(a.parameters)
        for p in params:
            if p not in own:
                out.add("foreign param", "domain", f"action '{a.name}' uses the parameter '{p.name}' which is not one of its own parameters",
                        hint=f"use {a.name}.parameter('name') of this action (parameters of another action do not carry over)")
        if idx >= 1:
            for o in objects:
                uses.object(o, f"action '{a.name}'")
        for label, c in conds:
            if c.is_false():
                out.add("const precondition", "domain",
                        f"a precondition of action '{a.name}' is the constant false, so the action can never be applied",
                        hint="did you write `x == y`? On UP expressions `==` yields a Python bool; use Equals(x, y)")
            elif c.is_true():
                out.add("const precondition", "domain", f"a precondition of action '{a.name}' is the constant true (has no effect)",
                        hint="did you write `x == y` or `x != y`? Use Equals(x, y) / Not(Equals(x, y))", warning=True)
    if stage == "domain" and problem.all_objects:
        out.add("domain objects", "domain",
                f"the domain part added {len(problem.all_objects)} object(s) ({', '.join(o.name for o in problem.all_objects[:5])}); "
                "objects normally belong in the initial_state part", warning=True,
                hint="move problem.add_object(...) into the initial_state part unless they are domain constants")
    _check_names(problem, out)

    # ---- initial state -----------------------------------------------------------------------
    if idx >= 1:
        if not problem.all_objects:
            out.add("no objects", "initial_state", "the problem has no objects",
                    hint="add objects in the initial_state part: problem.add_object(Object('b1', Block))")
        explicit = problem.explicit_initial_values
        for fe, v in explicit.items():
            uses.fluent(fe.fluent(), f"initial value '{fe} := {v}'")
            for o in scan([fe, v])[1]:
                uses.object(o, f"initial value '{fe} := {v}'")
        # undefined initial values
        counts: dict[Any, int] = {}
        for fe in explicit:
            counts[fe.fluent()] = counts.get(fe.fluent(), 0) + 1
        for f in problem.fluents:
            if f in problem.fluents_defaults:
                continue
            ground = 1
            for p in f.signature:
                ground *= len(list(problem.objects(p.type))) if p.type.is_user_type() else 0
            missing = ground - counts.get(f, 0)
            if missing <= 0:
                continue
            if is_numeric_type(f.type):
                out.add("numeric init", "initial_state",
                        f"the numeric fluent '{f.name}' has no default and {missing} of its {ground} value(s) are not set in the initial state",
                        hint=f"set every value with problem.set_initial_value({f.name}(...), number) in the initial_state part, "
                             f"or give a default in the domain part: problem.add_fluent({f.name}, default_initial_value=0)")
            else:
                out.add("symbolic init", "initial_state",
                        f"the fluent '{f.name}' has no default and {missing} of its {ground} value(s) are not set",
                        hint=f"add it with problem.add_fluent({f.name}, default_initial_value=False) in the domain part "
                             "(bool), or set every value", warning=True)
        for a in problem.actions:
            for p in a.parameters:
                if p.type.is_user_type() and problem.all_objects and not any(True for _ in problem.objects(p.type)):
                    out.add("no objects of type", "initial_state",
                            f"there are no objects of type '{p.type}', so action '{a.name}' can never be applied",
                            hint=f"add objects of type {p.type} if the action is needed", warning=True)
                    break

    # ---- goal --------------------------------------------------------------------------------
    if idx >= 2:
        goals = list(problem.goals)
        if not goals:
            out.add("no goals", "goal", "the problem has no goals",
                    hint="add goals in the goal part, e.g. problem.add_goal(on(b1, b2))")
        for g in goals:
            fluents, objects, params = scan([g])
            for f in fluents:
                uses.fluent(f, f"goal '{g}'")
            for o in objects:
                uses.object(o, f"goal '{g}'")
            if params:
                out.add("goal params", "goal", f"the goal '{g}' uses action parameters ({', '.join(p.name for p in params)})",
                        hint="goals may only use objects (or Variable(...) inside Exists/Forall)")
            if g.is_false():
                out.add("const goal", "goal", "a goal is the constant false, so the problem is unsolvable",
                        hint="did you write `x == y`? On UP expressions `==` yields a Python bool; use Equals(x, y)")
            elif g.is_true():
                out.add("const goal", "goal", "a goal is the constant true (it has no effect)",
                        hint="did you write `x == y` or `x != y`? Use Equals(x, y) / Not(Equals(x, y))", warning=True)
    for m in getattr(problem, "quality_metrics", []):
        exprs = [getattr(m, "expression", None)]
        exprs += list(getattr(m, "costs", {}).values()) + list(getattr(m, "goals", {}).keys())
        fluents, objects, _ = scan([e for e in exprs if hasattr(e, "node_type")])
        for f in fluents:
            uses.fluent(f, f"quality metric {type(m).__name__}")
        for o in objects:
            uses.object(o, f"quality metric {type(m).__name__}")
    uses.report(out)
    if idx >= 2 and problem.goals and not out.any_blocking():
        _check_goal_satisfied(problem, list(problem.goals), out)

    issues = out.finish()
    blocked = any(not is_warning(i) for i in issues)
    pddl: tuple[str, str] | None = None
    try:
        pddl = to_pddl(problem)
    except Exception as exc:  # noqa: BLE001
        if blocked:  # the export failure is most likely a consequence of the issues already listed
            return issues, None
        issues.append(CodeIssue(
            part="domain" if stage == "domain" else "combined", kind="structure",
            exception_type=type(exc).__name__,
            message=f"the problem cannot be exported to PDDL: {type(exc).__name__}: {cut_text(str(exc))}",
            hint="use only features PDDL can express: object-typed action parameters, bool/numeric fluents, "
                 "instantaneous or durative actions"))
    return issues, pddl


def _check_goal_satisfied(problem: Any, goals: list[Any], out: _Issues) -> None:
    """Warn when every goal already holds in the initial state (the plan would be empty)."""
    if goals_hold_initially(problem, goals):
        out.add("goal satisfied", "goal",
                "all goals already hold in the initial state, so the plan is empty",
                hint="check that the goal describes the desired final state, not the current one", warning=True)


def check_problem(problem: Any, stage: Stage) -> list[CodeIssue]:
    """Structural checks of a built problem up to ``stage`` (kind='structure', part = where the fix belongs).

    Includes a trial PDDL export (a failure becomes an issue). Non-blocking findings carry the
    :data:`WARNING_PREFIX`.
    """
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, not {stage!r}")
    quiet_env()
    return check(problem, stage)[0]
