"""The code parts as Python: a light lint for Python ``and``/``or``/``not``/``==``/``!=`` inside UP
expression calls (``add_precondition``, ``add_goal``, ``And`` ...), which silently build the wrong
condition, and runtime exceptions turned into issues with hints for the common UP mistakes."""

from __future__ import annotations

import ast
import difflib
import re
import traceback
from typing import Any, Iterable

# UP is imported eagerly (the package's reason: the zygote preloads it)
import unified_planning.shortcuts as _up_shortcuts

from tapas_mcp.planning.model.common import cut_text, source_line
from tapas_mcp.results import CodeIssue, Stage

__all__ = ["lint", "runtime_issue"]

# UP calls whose arguments are UP expressions: Python `and`/`or`/`not`/`==` inside them is a bug.
_EXPR_CALLS = {
    "add_precondition", "add_goal", "add_effect", "add_condition", "add_increase_effect",
    "add_decrease_effect", "add_state_invariant", "add_trajectory_constraint", "add_timed_goal",
    "And", "Or", "Not", "Implies", "Iff", "Exists", "Forall", "Always", "Sometime",
    "AtMostOnce", "SometimeBefore", "SometimeAfter",
}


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


def lint(code: str, part: Stage) -> list[CodeIssue]:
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
                    source_line=source_line(code, node.lineno), hint=hint,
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


def runtime_issue(exc: BaseException, part: Stage, code: str, ns: dict[str, Any]) -> CodeIssue:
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
    name = cut_text(type(exc).__name__, 200)  # the submitted code names its own exception classes too
    src = source_line(code, line)
    hint = _hint_for(exc, part, ns, src)
    return CodeIssue(
        part=part, kind="runtime", line=line, source_line=src,
        exception_type=name,
        message=f"{name}: {cut_text(str(exc) or repr(exc))}{where}",
        hint=cut_text(hint) if hint else None,
    )
