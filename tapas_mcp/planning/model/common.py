"""What the model build's parts share: warnings among the issues, the parts of UP actions and
expressions, bounded text of exceptions."""

from __future__ import annotations

from fractions import Fraction
from typing import Any, Iterable

from tapas_mcp.results import CodeIssue

__all__ = ["WARNING_PREFIX", "MAX_EXCEPTION_CHARS", "is_warning", "blocking_issues", "type_str", "scan",
           "action_parts", "effect_exprs", "is_numeric_type", "source_line", "cut_text"]

WARNING_PREFIX = "warning: "
#: at most this many characters of an exception's (or warning's) text raised by submitted code reach an issue
MAX_EXCEPTION_CHARS = 2_000


def is_warning(issue: CodeIssue) -> bool:
    """True for non-blocking issues (message starts with :data:`WARNING_PREFIX`)."""
    return issue.message.startswith(WARNING_PREFIX)


def blocking_issues(issues: Iterable[CodeIssue]) -> list[CodeIssue]:
    """The issues that make a build fail (everything except warnings)."""
    return [i for i in issues if not is_warning(i)]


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


def is_numeric_type(t: Any) -> bool:
    return bool(t.is_int_type() or t.is_real_type())


def scan(exprs: Iterable[Any]) -> tuple[list[Any], list[Any], list[Any]]:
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


def action_parts(action: Any) -> tuple[list[tuple[str, Any]], list[tuple[str, Any]]]:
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


def effect_exprs(e: Any) -> list[Any]:
    out = [e.fluent, e.value]
    if e.is_conditional():
        out.append(e.condition)
    return out


def source_line(code: str, line: int | None) -> str | None:
    if not line:
        return None
    lines = code.splitlines()
    return lines[line - 1].strip() if 0 < line <= len(lines) else None


def cut_text(text: str, limit: int = MAX_EXCEPTION_CHARS) -> str:
    """``text`` cut to ``limit`` characters, with a marker saying how much was cut (the code that
    raised it chose its length; a result, and the LLM reading it, should not pay for it)."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… [{len(text) - limit} more characters cut]"
