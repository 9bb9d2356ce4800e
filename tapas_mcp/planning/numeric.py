"""Numeric UP expressions, for the bounded-integer compilation (:mod:`tapas_mcp.planning.compile_ints`)
and the model build: constants, evaluation, linear forms, interval arithmetic, substitution inside
quantifiers, and the declared bounds of numeric fluents written into actions as preconditions."""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any, Callable, Iterable

__all__ = ["NotCompilable", "Interval", "add_bound_preconditions", "const_of", "evaluate", "linear", "interval",
           "interval_of_linear", "iv_add", "iv_mul", "variables", "replace", "conjuncts", "integral_bound",
           "is_comparison"]

Interval = tuple[Fraction | None, Fraction | None]  # None: unbounded on that side


class NotCompilable(Exception):
    """Why the problem cannot be compiled (the message is the reason given to the user)."""


def add_bound_preconditions(problem: Any) -> int:
    """Write the declared bounds of numeric fluents (``IntType(0, 4)``) into the actions, in place:
    each effect on a bounded fluent gets the precondition that its new value stays within them
    (``height(p) + 1 <= 4`` for ``height(p) += 1``). That is UP's semantics (an action whose new
    state leaves a fluent's bounds is not applicable), stated so that it survives a PDDL export,
    which has no bounded types. Quantified effects are left alone. Returns the number of
    preconditions added."""
    em = problem.environment.expression_manager
    added = 0
    for a in getattr(problem, "actions", []):
        if not hasattr(a, "add_precondition"):
            continue
        for e in list(getattr(a, "effects", [])):
            t = e.fluent.type
            lo, hi = getattr(t, "lower_bound", None), getattr(t, "upper_bound", None)
            if not (t.is_int_type() or t.is_real_type()) or (lo is None and hi is None) or e.is_forall():
                continue
            step = const_of(e.value)
            if e.kind.name == "ASSIGN":
                new, up, down = e.value, True, True
                if step is not None:
                    continue  # a constant out of the bounds is refused by UP when the effect is added
            else:
                sign = 1 if e.kind.name == "INCREASE" else -1
                new = em.Plus(e.fluent, e.value) if sign > 0 else em.Minus(e.fluent, e.value)
                up = step is None or sign * step > 0
                down = step is None or sign * step < 0
            conds = ([em.LE(new, hi)] if up and hi is not None else []) + ([em.LE(lo, new)] if down and lo is not None
                                                                           else [])
            for c in conds:
                a.add_precondition(em.Implies(e.condition, c) if e.is_conditional() else c)
                added += 1
    return added


def const_of(node: Any) -> Fraction | None:
    if node.is_int_constant() or node.is_real_constant():
        return Fraction(node.constant_value())
    return None


def is_comparison(node: Any, numeric: Callable[[Any], bool]) -> bool:
    if node.is_le() or node.is_lt():
        return True
    return node.is_equals() and any(numeric(a) for a in node.args)


def evaluate(node: Any, values: dict[Any, Fraction]) -> Any:
    """Value of a numeric expression or comparison, given the values of its fluent terms."""
    if node in values:
        return values[node]
    c = const_of(node)
    if c is not None:
        return c
    args = [evaluate(a, values) for a in node.args]
    if node.is_plus():
        return sum(args, Fraction(0))
    if node.is_minus():
        return args[0] - sum(args[1:], Fraction(0)) if len(args) > 1 else -args[0]
    if node.is_times():
        return math.prod(args, start=Fraction(1))
    if node.is_div():
        return None if args[1] == 0 or args[0] is None else args[0] / args[1]
    if any(a is None for a in args):
        return False
    if node.is_le():
        return args[0] <= args[1]
    if node.is_lt():
        return args[0] < args[1]
    if node.is_equals():
        return args[0] == args[1]
    raise NotCompilable(f"unsupported numeric expression {node}")


def linear(node: Any, is_term: Callable[[Any], bool]) -> tuple[dict[Any, Fraction], Fraction] | None:
    """``node`` as (coefficients of its fluent terms, constant), or None when not linear."""
    if is_term(node):
        return {node: Fraction(1)}, Fraction(0)
    c = const_of(node)
    if c is not None:
        return {}, c
    parts = [linear(a, is_term) for a in node.args]
    if any(p is None for p in parts):
        return None
    if node.is_plus() or node.is_minus():
        out: dict[Any, Fraction] = {}
        const = Fraction(0)
        for i, (coefs, k) in enumerate(parts):
            sign = -1 if node.is_minus() and (i > 0 or len(parts) == 1) else 1
            const += sign * k
            for t, v in coefs.items():
                out[t] = out.get(t, Fraction(0)) + sign * v
        return {t: v for t, v in out.items() if v}, const
    if node.is_times():
        coefs, const = {}, Fraction(1)
        for pc, pk in parts:
            if pc and coefs:
                return None
            if pc:
                coefs = {t: v * const for t, v in pc.items()}
                const = pk * const
            else:
                coefs = {t: v * pk for t, v in coefs.items()}
                const *= pk
        return coefs, const
    return None


def iv_add(a: Interval, b: Interval, sign: int = 1) -> Interval:
    if sign < 0:
        b = (None if b[1] is None else -b[1], None if b[0] is None else -b[0])
    lo = None if a[0] is None or b[0] is None else a[0] + b[0]
    hi = None if a[1] is None or b[1] is None else a[1] + b[1]
    return lo, hi


def iv_mul(a: Interval, b: Interval) -> Interval:
    if None in a or None in b:
        return None, None
    prods = [x * y for x in a for y in b]  # type: ignore[operator]
    return min(prods), max(prods)


def interval(node: Any, ranges: Callable[[Any], Interval], is_term: Callable[[Any], bool]) -> Interval:
    if is_term(node):
        return ranges(node)
    c = const_of(node)
    if c is not None:
        return c, c
    args = [interval(a, ranges, is_term) for a in node.args]
    if node.is_plus():
        out: Interval = (Fraction(0), Fraction(0))
        for a in args:
            out = iv_add(out, a)
        return out
    if node.is_minus():
        if len(args) == 1:
            return iv_add((Fraction(0), Fraction(0)), args[0], -1)
        out = args[0]
        for a in args[1:]:
            out = iv_add(out, a, -1)
        return out
    if node.is_times():
        out = (Fraction(1), Fraction(1))
        for a in args:
            out = iv_mul(out, a)
        return out
    return None, None


def interval_of_linear(coefs: dict[Any, Fraction], const: Fraction,
                        ranges: Callable[[Any], Interval]) -> Interval:
    out: Interval = (const, const)
    for t, k in coefs.items():
        out = iv_add(out, iv_mul((k, k), ranges(t)))
    return out


def variables(node: Any) -> set[str]:
    """Names of the quantifier variables occurring in ``node``."""
    out: set[str] = set()
    stack = [node]
    while stack:
        n = stack.pop()
        if n.is_variable_exp():
            out.add(n.variable().name)
        elif n.is_exists() or n.is_forall():
            out.update(v.name for v in n.variables())
        stack.extend(n.args)
    return out


def replace(node: Any, subst: dict[Any, Any], em: Any) -> Any:
    """``node`` with the subexpressions in ``subst`` replaced, inside quantifiers too (UP's
    ``substitute`` leaves alone what mentions a quantified variable)."""
    if node in subst:
        return subst[node]
    if not node.args:
        return node
    args = tuple(replace(a, subst, em) for a in node.args)
    if all(x is y for x, y in zip(args, node.args)):
        return node
    return em.create_node(node.node_type, args, node._content.payload)


def conjuncts(conds: Iterable[Any]) -> list[Any]:
    out, stack = [], list(reversed(list(conds)))
    while stack:
        c = stack.pop()
        if c.is_and():
            stack.extend(reversed(c.args))
        else:
            out.append(c)
    return out


def integral_bound(x: Fraction, upper: bool, strict: bool) -> Fraction:
    if upper:
        return Fraction(math.ceil(x) - 1 if strict else math.floor(x))
    return Fraction(math.floor(x) + 1 if strict else math.ceil(x))
