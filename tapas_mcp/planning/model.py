"""Build a Unified Planning problem from the three code parts, check it, summarise it, export PDDL.

Pure functions on UP objects, run in-process: the caller (the sandbox job ``build_model``) provides
isolation and captures what the code prints. Conventions for the code parts are in
``docs/CONTRACTS.md``: ``domain`` -> ``initial_state`` -> ``goal`` run in ONE namespace and leave a
``unified_planning.model.Problem`` in the variable ``problem``.

Issue severity
--------------
:class:`~tapas_mcp.results.CodeIssue` has no severity field. Non-blocking findings (e.g. "the goal
already holds in the initial state", "objects belong in the initial_state part") are reported as
issues whose ``message`` starts with :data:`WARNING_PREFIX` (``"warning: "``). Use
:func:`is_warning` / :func:`blocking_issues`; ``ModelBuild.ok`` is true when no *blocking* issue was
found (warnings allowed).

What is checked
---------------
* per part: syntax; a light lint for Python ``and``/``or``/``not``/``==``/``!=`` inside UP expression
  calls (``add_precondition``, ``add_goal``, ``And`` ...), which silently build the wrong condition;
  runtime exceptions with hints for the common UP mistakes;
* the result: ``problem`` exists and is a ``Problem`` (a later part rebinding it is a warning);
* :func:`check_problem`: declared fluents/objects/types, at least one action+fluent / object / goal
  depending on the stage, numeric fluents initialised, constant true/false conditions, goal already
  true (warning), PDDL name clashes (warning) and a trial PDDL export.

Where an issue's ``part`` points
--------------------------------
Runtime errors point at the part that raised (``line`` is the line in THAT part). Structural issues
point at the part where the fix belongs: an undeclared fluent -> ``domain`` (add it with
``problem.add_fluent``) even when it is used by the goal; an undeclared object -> ``initial_state``
(add it with ``problem.add_object``); a missing or constant goal -> ``goal``.
"""

from __future__ import annotations

import ast
import builtins
import difflib
import logging
import re
import time
import traceback
import warnings
from fractions import Fraction
from typing import Any, Iterable

# UP is imported eagerly: the sandbox preloads this module in its zygote, and after hardening a
# child may no longer read files, so nothing may be imported lazily on the job path.
import unified_planning.model.walkers  # noqa: F401  (StateEvaluator)
import unified_planning.shortcuts as _up_shortcuts
from unified_planning.io import PDDLWriter
from unified_planning.model import Problem as _UPProblem
from unified_planning.model.fluent import get_all_fluent_exp

from tapas_mcp.planning.analysis import goals_hold_initially
from tapas_mcp.planning.compile_ints import add_bound_preconditions
from tapas_mcp.results import (
    ActionInfo,
    CodeIssue,
    CodePart,
    FluentInfo,
    ModelBuild,
    ModelSummary,
    ObjectInfo,
    Param,
    STAGES,
    Stage,
    TypeInfo,
)

__all__ = [
    "WARNING_PREFIX",
    "MAX_LISTED",
    "MAX_EXCEPTION_CHARS",
    "exec_parts",
    "job_build_model",
    "check_problem",
    "summarize",
    "to_pddl",
    "is_warning",
    "blocking_issues",
    "type_str",
]

log = logging.getLogger(__name__)

WARNING_PREFIX = "warning: "
MAX_LISTED = 200  # cap for listed initial values / goals / objects in a summary
_MAX_ISSUES_PER_CHECK = 20  # do not drown the reader: cap repeated issues of one kind
_GROUND_LIMIT = 200_000  # skip checks that need to enumerate more ground atoms than this
#: at most this many characters of an exception's (or warning's) text raised by submitted code reach an issue
MAX_EXCEPTION_CHARS = 2_000

# UP calls whose arguments are UP expressions: Python `and`/`or`/`not`/`==` inside them is a bug.
_EXPR_CALLS = {
    "add_precondition", "add_goal", "add_effect", "add_condition", "add_increase_effect",
    "add_decrease_effect", "add_state_invariant", "add_trajectory_constraint", "add_timed_goal",
    "And", "Or", "Not", "Implies", "Iff", "Exists", "Forall", "Always", "Sometime",
    "AtMostOnce", "SometimeBefore", "SometimeAfter",
}


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def is_warning(issue: CodeIssue) -> bool:
    """True for non-blocking issues (message starts with :data:`WARNING_PREFIX`)."""
    return issue.message.startswith(WARNING_PREFIX)


def blocking_issues(issues: Iterable[CodeIssue]) -> list[CodeIssue]:
    """The issues that make a build fail (everything except warnings)."""
    return [i for i in issues if not is_warning(i)]


def _quiet_env() -> Any:
    """The global UP environment with engine credits switched off."""
    env = _up_shortcuts.get_environment()
    env.credits_stream = None
    return env


def _num(v: Any) -> str:
    if isinstance(v, Fraction):
        return str(v.numerator) if v.denominator == 1 else f"{float(v):g}"
    return str(v)


def type_str(t: Any) -> str:
    """Compact type name: 'bool', 'int', 'int[0,100]', 'int[0,inf]', 'real', 'real[0,1.5]', or a user type name."""
    if t.is_bool_type():
        return "bool"
    if t.is_user_type():
        return t.name
    if t.is_int_type() or t.is_real_type():
        base = "int" if t.is_int_type() else "real"
        lo, hi = t.lower_bound, t.upper_bound
        if lo is None and hi is None:
            return base
        return f"{base}[{'-inf' if lo is None else _num(lo)},{'inf' if hi is None else _num(hi)}]"
    return str(t)


def _is_numeric_type(t: Any) -> bool:
    return bool(t.is_int_type() or t.is_real_type())


def _scan(exprs: Iterable[Any]) -> tuple[list[Any], list[Any], list[Any]]:
    """Fluents, objects and parameters referenced by UP expressions (ordered, de-duplicated)."""
    fluents: dict[Any, None] = {}
    objects: dict[Any, None] = {}
    params: dict[Any, None] = {}
    seen: set[int] = set()
    stack = [e for e in exprs if e is not None]
    while stack:
        e = stack.pop()
        if id(e) in seen or not hasattr(e, "node_type"):
            continue
        seen.add(id(e))
        if e.is_fluent_exp():
            fluents.setdefault(e.fluent(), None)
        elif e.is_object_exp():
            objects.setdefault(e.object(), None)
        elif e.is_parameter_exp():
            params.setdefault(e.parameter(), None)
        stack.extend(e.args)
    return list(fluents), list(objects), list(params)


def _action_parts(action: Any) -> tuple[list[tuple[str, Any]], list[tuple[str, Any]]]:
    """(conditions, effects) of an action as (label, item) pairs; label is '' or a timing."""
    conds: list[tuple[str, Any]] = []
    effs: list[tuple[str, Any]] = []
    if hasattr(action, "preconditions"):
        conds.extend(("", c) for c in action.preconditions)
    elif hasattr(action, "conditions"):
        for interval, cl in action.conditions.items():
            conds.extend((str(interval), c) for c in cl)
    effects = getattr(action, "effects", [])
    if isinstance(effects, dict):
        for timing, el in effects.items():
            effs.extend((str(timing), e) for e in el)
    else:
        effs.extend(("", e) for e in effects)
    return conds, effs


def _effect_exprs(e: Any) -> list[Any]:
    out = [e.fluent, e.value]
    if e.is_conditional():
        out.append(e.condition)
    return out


def _source_line(code: str, line: int | None) -> str | None:
    if not line:
        return None
    lines = code.splitlines()
    return lines[line - 1].strip() if 0 < line <= len(lines) else None


# --------------------------------------------------------------------------------------------
# lint: Python boolean operators / == on UP expressions
# --------------------------------------------------------------------------------------------

def _call_name(node: ast.Call) -> str | None:
    f = node.func
    if isinstance(f, ast.Name):
        return f.id
    if isinstance(f, ast.Attribute):
        return f.attr
    return None


def _expr_nodes(root: ast.AST) -> Iterable[ast.AST]:
    """Nodes of ``root`` that become part of the UP expression: plain-Python tests (comprehension
    ``if`` filters, ``x if test else y`` tests, lambda bodies) are skipped."""
    stack = [root]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(node, ast.comprehension) and child in node.ifs:
                continue
            if isinstance(node, ast.IfExp) and child is node.test:
                continue
            if isinstance(node, ast.Lambda):
                continue
            stack.append(child)


def _lint(code: str, part: Stage) -> list[CodeIssue]:
    """Python `and`/`or`/`not`/`==`/`!=` inside UP expression calls silently build the wrong thing."""
    try:
        tree = ast.parse(code)
    except SyntaxError:
        return []
    issues: list[CodeIssue] = []
    seen: set[tuple[int, str]] = set()
    for call in ast.walk(tree):
        if not isinstance(call, ast.Call) or _call_name(call) not in _EXPR_CALLS:
            continue
        for arg in list(call.args) + [k.value for k in call.keywords]:
            for node in _expr_nodes(arg):
                what = hint = None
                if isinstance(node, ast.BoolOp):
                    op = "and" if isinstance(node.op, ast.And) else "or"
                    what, hint = f"Python `{op}`", f"use {'And' if op == 'and' else 'Or'}(a, b) instead of `a {op} b`"
                elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
                    what, hint = "Python `not`", "use Not(x) instead of `not x`"
                elif isinstance(node, ast.Compare) and any(isinstance(o, (ast.Eq, ast.NotEq)) for o in node.ops):
                    what = "Python `==`/`!=`"
                    hint = ("use Equals(a, b) (or Not(Equals(a, b))); on UP expressions `==` compares the "
                            "expressions themselves and yields a plain True/False")
                if what is None:
                    continue
                key = (node.lineno, what)
                if key in seen:
                    continue
                seen.add(key)
                issues.append(CodeIssue(
                    part=part, kind="structure", line=node.lineno, col=node.col_offset + 1,
                    source_line=_source_line(code, node.lineno), hint=hint,
                    message=f"{what} inside {_call_name(call)}(...) does not build a UP expression; "
                            "it is evaluated by Python to a single operand or a bool",
                ))
    return issues


# --------------------------------------------------------------------------------------------
# runtime errors -> issues
# --------------------------------------------------------------------------------------------

def _close(name: str, names: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(name, [n for n in names if not n.startswith("__")], n=3, cutoff=0.6)


def _hint_for(exc: BaseException, part: Stage, ns: dict[str, Any], src: str | None) -> str | None:
    """A hint for the common UP mistakes."""
    name = type(exc).__name__
    msg = str(exc)
    if isinstance(exc, NameError):
        missing = getattr(exc, "name", None) or (re.findall(r"name '([^']+)'", msg) or [""])[0]
        if missing == "problem":
            if part == "domain":
                return "create it in the domain part: problem = Problem('my_domain'), then add fluents and actions"
            return "the domain part must create `problem = Problem(...)`; later parts reuse that variable"
        if missing and hasattr(_up_shortcuts, missing):
            return f"`{missing}` comes from UP: start the part with `from unified_planning.shortcuts import *`"
        close = _close(missing, ns)
        extra = f" Did you mean {', '.join(close)}?" if close else ""
        return (f"`{missing}` is not defined. Parts share one namespace in the order domain -> initial_state -> goal: "
                "define it (e.g. as a Python variable for the object/fluent) in an earlier part, or look it up with "
                f"problem.object('name') / problem.fluent('name').{extra}")
    if isinstance(exc, AttributeError):
        obj, attr = getattr(exc, "obj", None), getattr(exc, "name", None)
        if isinstance(obj, bool):
            return ("a plain Python True/False was used where a UP expression was expected: Python `==`, `and`, `or`, "
                    "`not` on UP expressions give bools; use Equals(a, b), And(...), Or(...), Not(...)")
        if isinstance(obj, str):
            return ("a string was used where a UP object was expected: types must be UserType(...) objects "
                    "(e.g. Block = UserType('Block')) and objects Object('a', Block); use the Python variables, not names")
        if obj is not None and attr:
            close = _close(attr, dir(obj))
            if close:
                return f"{type(obj).__name__} has no attribute '{attr}'; did you mean {', '.join(close)}?"
        if "'environment'" in msg:
            return "a plain Python value was passed where a UP expression (fluent, condition) was expected"
        return None
    if isinstance(exc, AssertionError) and "fluent field must be a fluent" in msg:
        return ("set_initial_value needs a fluent expression as first argument, e.g. "
                "problem.set_initial_value(on(a, b), True); objects, parameters and constants have no value")
    if isinstance(exc, AssertionError) and src and "add_goal" in src:
        return "add_goal needs a boolean condition, e.g. on(a, b) or GE(battery(r), 20); a numeric fluent alone is not a goal"
    if name == "UPExpressionDefinitionError" and "arity" in msg:
        return "call the fluent with exactly as many objects/parameters as it was declared with (see its signature)"
    if name == "UPTypeError":
        if "Initial value assignment" in msg:
            return ("the value does not match the fluent's type: bool fluents take True/False, int fluents ints "
                    "within their bounds (IntType(lo, hi)), real fluents ints or Fraction('1/2'); floats are not exact, "
                    "use Fraction or a RealType fluent")
        if "effect has an incompatible value type" in msg and "integer" in msg.split("//")[0] and "real" in msg:
            return ("the fluent is an int but the value is a fraction/float: use whole numbers, or declare the "
                    "fluent with RealType() (values may then be ints, floats or Fraction)")
        if "effect has an incompatible value type" in msg:
            return ("the effect value must have the fluent's type: True/False for bool fluents, a number/numeric "
                    "expression for numeric ones (use add_increase_effect/add_decrease_effect for += / -=)")
        if "not well-formed" in msg:
            return ("an argument has the wrong type: fluent arguments must be objects or parameters of the declared "
                    "UserType (or a subtype); numbers compare with GE/GT/LE/LT or >=, >, <=, <")
        if "Variable" in msg:
            return "Exists/Forall take a condition and Variable(...) objects, e.g. Exists(on(v, a), v) with v = Variable('v', Block)"
        return "check the argument types against the fluent/action signatures"
    if name == "UPValueError":
        if "is not defined" in msg:
            return ("look-ups by name only find what was added to the problem: add it first "
                    "(problem.add_fluent / problem.add_object / problem.add_action) or fix the spelling")
        return None
    if name == "UPProblemDefinitionError" and "already defined" in msg:
        return ("every type, fluent, action and object needs a distinct name; do not add the same thing twice "
                "(e.g. an object in both the domain and the initial_state part)")
    if name == "UPConflictingEffectsException":
        return "an action cannot assign and increase/decrease the same fluent, or assign it two different values"
    if isinstance(exc, KeyError):
        return ("a dictionary look-up failed; to look up UP elements by name use problem.fluent('name') / "
                "problem.object('name') after adding them")
    if isinstance(exc, TypeError) and ("unexpected keyword" in msg or "positional argument" in msg):
        return ("check the call signature, e.g. Fluent('on', BoolType(), x=Block, y=Block), "
                "InstantaneousAction('move', r=Robot, frm=Room), problem.add_fluent(f, default_initial_value=False)")
    if isinstance(exc, TypeError) and "float" in msg:
        return "use ints or Fraction for numeric values in UP"
    return None


def _cut_text(text: str, limit: int = MAX_EXCEPTION_CHARS) -> str:
    """``text`` cut to ``limit`` characters, with a marker saying how much was cut (the code that
    raised it chose its length; a result, and the LLM reading it, should not pay for it)."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… [{len(text) - limit} more characters cut]"


def _runtime_issue(exc: BaseException, part: Stage, code: str, ns: dict[str, Any]) -> CodeIssue:
    fname = f"<{part}>"
    # lookup_lines=False: do not read UP's source files (the hardened child may not be able to)
    frames = traceback.StackSummary.extract(traceback.walk_tb(exc.__traceback__), lookup_lines=False)
    mine = [f for f in frames if f.filename == fname]
    line = mine[-1].lineno if mine else None
    # If the error surfaced in a helper defined in another part, say so.
    inner = [f for f in frames if f.filename.startswith("<") and f.filename != fname]
    where = ""
    if inner and mine and frames.index(inner[-1]) > frames.index(mine[-1]):
        where = f" (raised inside code from the {inner[-1].filename.strip('<>')} part, line {inner[-1].lineno})"
    name = _cut_text(type(exc).__name__, 200)  # the submitted code names its own exception classes too
    src = _source_line(code, line)
    hint = _hint_for(exc, part, ns, src)
    return CodeIssue(
        part=part, kind="runtime", line=line, source_line=src,
        exception_type=name,
        message=f"{name}: {_cut_text(str(exc) or repr(exc))}{where}",
        hint=_cut_text(hint) if hint else None,
    )


# --------------------------------------------------------------------------------------------
# exec_parts
# --------------------------------------------------------------------------------------------

def exec_parts(parts: list[CodePart], stage: Stage, *, namespace: dict[str, Any] | None = None) -> ModelBuild:
    """Run the code parts (domain -> initial_state -> goal, up to ``stage``) in one namespace.

    Each part is compiled separately (filename ``"<domain>"`` etc.) so runtime errors are reported
    with the line in that part. Parts beyond ``stage`` are ignored; a missing required part is an
    issue. On success the variable ``problem`` must be a UP ``Problem``; it is then checked
    (:func:`check_problem`), summarised (:func:`summarize`) and exported to PDDL (:func:`to_pddl`).

    ``namespace`` lets the caller supply the globals dict (default: a fresh one with the normal
    builtins). Output printed by the code is not captured here.
    """
    t0 = time.perf_counter()
    _quiet_env()
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, not {stage!r}")
    wanted = STAGES[: STAGES.index(stage) + 1]
    issues: list[CodeIssue] = []

    by_stage: dict[str, CodePart] = {}
    for p in parts:
        p = p if isinstance(p, CodePart) else CodePart.model_validate(p)
        if p.stage not in wanted:
            continue
        if p.stage in by_stage:
            issues.append(CodeIssue(part=p.stage, kind="structure",
                                    message=f"the {p.stage} part was given more than once",
                                    hint="send exactly one code string per part"))
        by_stage[p.stage] = p
    for st in wanted:
        if st not in by_stage:
            issues.append(CodeIssue(
                part=st, kind="structure", message=f"the {st} part is missing (needed to build up to stage '{stage}')",
                hint={"domain": "write the domain code: types, fluents, actions and problem = Problem(...)",
                      "initial_state": "write the initial_state code: problem.add_object(...) and problem.set_initial_value(...)",
                      "goal": "write the goal code: problem.add_goal(...)"}[st]))
    if issues:
        return ModelBuild(ok=False, stage=stage, issues=issues, elapsed_s=time.perf_counter() - t0)

    ns: dict[str, Any] = namespace if namespace is not None else {"__name__": "__tapas_model__",
                                                                  "__builtins__": builtins}
    failed = False
    owner: dict[str, Any] = {}  # part -> the `problem` object after that part ran
    for st in wanted:
        code = by_stage[st].code
        try:
            compiled = compile(code, f"<{st}>", "exec", dont_inherit=True)
        except SyntaxError as exc:
            issues.append(CodeIssue(
                part=st, kind="syntax", line=exc.lineno, col=exc.offset,
                source_line=(exc.text or "").strip() or _source_line(code, exc.lineno),
                exception_type=type(exc).__name__, message=f"{type(exc).__name__}: {exc.msg}",
                hint="fix the Python syntax of this part"))
            failed = True
            break
        issues.extend(_lint(code, st))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                exec(compiled, ns)
            except (Exception, SystemExit) as exc:  # noqa: BLE001 - user code: every error is feedback
                issues.append(_runtime_issue(exc, st, code, ns))
                failed = True
        for w in caught[:5]:
            line = w.lineno if w.filename == f"<{st}>" else None
            issues.append(CodeIssue(part=st, kind="runtime", line=line, source_line=_source_line(code, line),
                                    exception_type=w.category.__name__,
                                    message=f"{WARNING_PREFIX}{w.category.__name__}: {_cut_text(str(w.message))}"))
        owner[st] = ns.get("problem")
        if failed:
            break

    problem = ns.get("problem")
    summary = domain_pddl = problem_pddl = None
    Problem = _UPProblem
    if "problem" not in ns:
        if not failed:
            issues.append(CodeIssue(
                part="domain", kind="output", message="the code did not define the variable `problem`",
                hint="the domain part must contain problem = Problem('name') and add the fluents and actions to it"))
    elif not isinstance(problem, Problem):
        culprit = next((st for st in wanted if st in owner and owner[st] is problem), "domain")
        issues.append(CodeIssue(
            part=culprit, kind="output",
            message=f"`problem` is a {type(problem).__name__}, not a unified_planning Problem",
            hint="assign problem = Problem('name') once in the domain part and never rebind the name"))
    else:
        # A later part replacing the domain's Problem object throws the domain away: common LLM mistake.
        first = owner.get("domain")
        for st in wanted[1:]:
            if st in owner and owner[st] is not first and isinstance(first, Problem):
                issues.append(CodeIssue(
                    part=st, kind="structure",
                    message=f"{WARNING_PREFIX}the {st} part created a new Problem and rebound `problem`; "
                            "fluents and actions added by the domain part are not in it unless re-added",
                    hint="do not write `problem = Problem(...)` outside the domain part; keep adding to the existing problem"))
                break
        try:
            summary = summarize(problem)
        except Exception as exc:  # noqa: BLE001
            log.warning("summarize failed: %r", exc)
            issues.append(CodeIssue(part="combined", kind="output",
                                    message=f"could not summarise the problem: {type(exc).__name__}: {exc}"))
        if not failed:
            s_issues, pddl = _check(problem, stage)
            issues.extend(s_issues)
            if pddl is not None:
                domain_pddl, problem_pddl = pddl

    ok = not blocking_issues(issues)
    return ModelBuild(ok=ok, stage=stage, issues=issues, summary=summary, domain_pddl=domain_pddl,
                      problem_pddl=problem_pddl, elapsed_s=round(time.perf_counter() - t0, 4))


# --------------------------------------------------------------------------------------------
# structural checks
# --------------------------------------------------------------------------------------------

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


def _check(problem: Any, stage: Stage) -> tuple[list[CodeIssue], tuple[str, str] | None]:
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
        conds, effs = _action_parts(a)
        exprs = [c for _, c in conds] + [x for _, e in effs for x in _effect_exprs(e)]
        fluents, objects, params = _scan(exprs)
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
            for o in _scan([fe, v])[1]:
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
            if _is_numeric_type(f.type):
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
            fluents, objects, params = _scan([g])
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
        fluents, objects, _ = _scan([e for e in exprs if hasattr(e, "node_type")])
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
            message=f"the problem cannot be exported to PDDL: {type(exc).__name__}: {_cut_text(str(exc))}",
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
    _quiet_env()
    return _check(problem, stage)[0]


# --------------------------------------------------------------------------------------------
# summary and PDDL
# --------------------------------------------------------------------------------------------

def _capped(items: list[str], cap: int = MAX_LISTED) -> list[str]:
    if len(items) <= cap:
        return items
    return items[:cap] + [f"... {len(items) - cap} more"]


def summarize(problem: Any) -> ModelSummary:
    """Compact, JSON-ready description of a UP problem (types, fluents, actions, objects, init, goals, features)."""
    types = [TypeInfo(name=t.name, parent=t.father.name if t.father is not None else None) for t in problem.user_types]
    defaults = problem.fluents_defaults
    fluents = [
        FluentInfo(name=f.name, type=type_str(f.type),
                   params=[Param(name=p.name, type=type_str(p.type)) for p in f.signature],
                   default=str(defaults[f]) if f in defaults else None)
        for f in problem.fluents
    ]
    actions = []
    for a in problem.actions:
        conds, effs = _action_parts(a)
        pre = [f"{lbl}: {c}" if lbl else str(c) for lbl, c in conds]
        duration = getattr(a, "duration", None)
        if duration is not None:
            pre.insert(0, f"duration {duration}")
        actions.append(ActionInfo(
            name=a.name, params=[Param(name=p.name, type=type_str(p.type)) for p in a.parameters],
            preconditions=pre, effects=[f"{lbl}: {e}" if lbl else str(e) for lbl, e in effs]))
    objects = [ObjectInfo(name=o.name, type=type_str(o.type)) for o in problem.all_objects]
    if len(objects) > MAX_LISTED * 5:
        extra = len(objects) - MAX_LISTED * 5
        objects = objects[: MAX_LISTED * 5] + [ObjectInfo(name=f"... {extra} more", type="")]
    init = []
    for fe, v in problem.explicit_initial_values.items():
        d = defaults.get(fe.fluent())
        if d is None and v.is_false():
            continue  # closed world: unset bool == false
        if d is not None and d == v:
            continue
        init.append(f"{fe} := {v}")
    goals = [str(g) for g in problem.goals]
    features: list[str] = []
    try:
        kind = problem.kind
        features = sorted(kind.features)
        numeric = bool(kind.has_int_fluents() or kind.has_real_fluents())
    except Exception as exc:  # noqa: BLE001 - broken problems still get a summary
        log.debug("problem.kind failed: %r", exc)
        numeric = any(_is_numeric_type(f.type) for f in problem.fluents)
    return ModelSummary(name=problem.name, types=types, fluents=fluents, actions=actions, objects=objects,
                        initial_values=_capped(init), goals=_capped(goals), features=features, numeric=numeric)


def to_pddl(problem: Any) -> tuple[str, str]:
    """(domain, problem) PDDL text via UP's PDDLWriter.

    Works on a clone: UP's ``initial_values`` (used by the writer) writes the defaults into the
    problem's explicit initial values, which would change later summaries. Declared bounds of
    numeric fluents become preconditions (PDDL has no bounded types; see
    :func:`~tapas_mcp.planning.compile_ints.add_bound_preconditions`).
    """
    _quiet_env()
    clone = problem.clone()
    add_bound_preconditions(clone)
    if type(clone) is _UPProblem:
        clone.__class__ = _ClosedWorldProblem
    writer = PDDLWriter(clone)
    return writer.get_domain(), writer.get_problem()


class _ClosedWorldProblem(_UPProblem):  # type: ignore[misc]
    """A Problem whose ``initial_values`` skips ground atoms of bool fluents defaulting to false.

    UP's PDDLWriter enumerates every ground atom of every fluent with a default (e.g. 62,500 for a
    2-ary fluent over 250 objects) only to drop the false ones; PDDL is closed-world, so the output
    is identical without them and large problems export in a fraction of the time.
    """

    @property
    def initial_values(self):  # type: ignore[override]
        res = dict(self.explicit_initial_values)
        for f in self.fluents:
            d = self.fluents_defaults.get(f)
            if d is None or (d.is_bool_constant() and d.is_false()):
                continue
            for fe in get_all_fluent_exp(self, f):
                res.setdefault(fe, d)
        return res


def job_build_model(payload: dict) -> dict:
    """Sandbox job handler: ``{"parts": [CodePart json], "stage": Stage}`` -> ``ModelBuild`` json."""
    parts = [CodePart.model_validate(p) for p in payload.get("parts", [])]
    return exec_parts(parts, payload.get("stage", "goal")).model_dump(mode="json")


_WARM_UP_DOMAIN = """\
from unified_planning.shortcuts import *
T = UserType("T")
p_ = Fluent("p_", BoolType(), t=T)
n_ = Fluent("n_", IntType(0, 9), t=T)
a = InstantaneousAction("a", t=T)
a.add_precondition(Not(p_(a.parameter("t"))))
a.add_precondition(GE(n_(a.parameter("t")), 1))
a.add_effect(p_(a.parameter("t")), True)
a.add_decrease_effect(n_(a.parameter("t")), 1)
problem = Problem("warm_up")
problem.add_fluent(p_, default_initial_value=False)
problem.add_fluent(n_, default_initial_value=0)
problem.add_action(a)
"""


def _warm_up() -> None:
    """Run every code path once (exec, lint, checks, goal evaluation, summary, PDDL, error mapping)
    so that all lazily imported UP/stdlib modules are loaded before the sandbox hardens."""
    try:
        good = [CodePart(stage="domain", code=_WARM_UP_DOMAIN),
                CodePart(stage="initial_state", code='o = Object("o", T)\nproblem.add_object(o)\n'
                                                     'problem.set_initial_value(n_(o), 2)\n'),
                CodePart(stage="goal", code="problem.add_goal(And(p_(o), Exists(p_(v), v := Variable('v', T))))\n"
                                            "problem.add_goal(Not(p_(o)) and p_(o))\n")]
        exec_parts(good, "goal")
        exec_parts([CodePart(stage="domain", code=_WARM_UP_DOMAIN + "problem.nope\nundefined_name\n")], "domain")
    except Exception as exc:  # pragma: no cover - warm-up is best effort
        log.debug("planning.model warm-up failed: %r", exc)


_warm_up()
