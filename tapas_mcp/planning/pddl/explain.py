"""What UP's PDDL reader says when it rejects a text, said in the user's terms.

UP's messages name internal names and positions in the normalised text; :func:`up_error` turns an
exception of the reader into a :class:`~tapas_mcp.errors.PDDLError` with a stable code (an undeclared
name, a type or arity error, a syntax error with its file, line and column), the original names
(:class:`~tapas_mcp.planning.pddl.names.NameMap`) and a hint drawn from the declarations.
"""

from __future__ import annotations

import re

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl.decls import NAME_RE, Decl, DomainDecls, ProblemDecls, parse_domain, parse_problem
from tapas_mcp.planning.pddl.normalize import NormalizedPDDL
from tapas_mcp.planning.pddl.normalize.base import near
from tapas_mcp.planning.pddl.sexpr import Atom, Source

__all__ = ["up_error"]


def up_error(exc: BaseException, norm: NormalizedPDDL) -> PDDLError:
    # pyparsing comes with UP (heavy); it is needed only once UP's reader has failed
    from pyparsing import ParseBaseException

    if isinstance(exc, RecursionError):
        return PDDLError("PDDL is nested too deeply for the parser", hint="flatten the formulas")
    if isinstance(exc, ParseBaseException):
        # which file? UP parses the domain first; find the file whose line matches
        label = "domain"
        if norm.problem is not None and exc.line and exc.line in norm.problem and exc.line not in norm.domain:
            label = "problem"
        snippet = (exc.line or "").strip()[:80]
        return PDDLError(f"{label} PDDL (line {exc.lineno}, col {exc.col}): syntax error near {snippet!r}"
                         + (f": {exc.msg}" if exc.msg else ""),
                         details={"file": label, "line": exc.lineno, "col": exc.col})
    msg = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else type(exc).__name__
    inner = re.match(r"^(\w+(?:Error|Exception))\((['\"])(.*)\2\)$", msg)  # UP wraps its errors: SyntaxError("UPTypeError('...')")
    kind, text = (inner.group(1), inner.group(3)) if inner else (type(exc).__name__, msg)
    mapped = _explain_up_message(text, norm)
    if mapped is not None:
        code, message, hint, details = mapped
        # UP raises SyntaxError for undeclared names too: name the UP class only when it says more
        return PDDLError(norm.names.display(message), code=code, hint=norm.names.display(hint),
                         details={**({"exception": kind} if inner else {}), "up_message": norm.names.display(text),
                                  **details})
    return PDDLError(norm.names.display(f"PDDL rejected by the parser: {text}"),
                     hint="check the expression named in the message against the domain's declarations",
                     details={"exception": kind})


def _declarations(norm: NormalizedPDDL) -> tuple[DomainDecls | None, ProblemDecls | None]:
    """The domain and problem structure of the normalised texts (None when they do not re-parse)."""
    try:
        dom = parse_domain(Source(norm.domain, "domain"))
        prob = parse_problem(Source(norm.problem, "problem")) if norm.problem is not None else None
        return dom, prob
    except PDDLError:
        return None, None


def _signature(name: Atom, decls: list[Decl]) -> str:
    args = " ".join(f"{d.name.text} - {d.type.text}" if isinstance(d.type, Atom) else d.name.text for d in decls)
    return f"({name.text}{' ' + args if args else ''})"


def _which_file(norm: NormalizedPDDL, line: int, col: int, needle: str) -> str | None:
    for label, text in (("domain", norm.domain), ("problem", norm.problem)):
        if text is None:
            continue
        lines = text.splitlines()
        if 0 < line <= len(lines) and needle in lines[line - 1][max(0, col - 2):]:
            return label
    return None


def _explain_up_message(text: str, norm: NormalizedPDDL) -> tuple[str, str, str, dict] | None:
    """(code, message, hint, details) for UP parser messages we understand, else None."""
    dom, prob = _declarations(norm)
    if dom is None:
        return None
    preds = {p[0].text: _signature(p[0], p[1]) for p in (*dom.predicates, *dom.functions)}
    objects = {d.name.text: (d.type.text if isinstance(d.type, Atom) else "object")
               for d in (*dom.constants, *(prob.objects if prob else []))}

    def where(line: int, col: int, needle: str) -> tuple[str, dict]:
        label = _which_file(norm, line, col, needle)
        return (f"{label} PDDL (line {line}, col {col})" if label else f"PDDL (line {line}, col {col})",
                {"file": label, "line": line, "col": col} if label else {"line": line, "col": col})

    m = re.match(r"Not able to handle: \(([^\s()]+)([^)]*)\) found at line: (\d+), col (\d+)", text)
    if m:
        head, expr = m.group(1), f"({m.group(1)}{m.group(2)})"
        loc, det = where(int(m.group(3)), int(m.group(4)), "(" + head)
        if head not in preds:
            return ("pddl_undeclared_name",
                    f"{loc}: {expr} uses {head!r}, which is not a declared predicate or function{near(head, list(preds))}",
                    f"declare it in the domain's (:predicates ...) or (:functions ...), e.g. ({head} ?x - <type> ...), "
                    f"or use a declared one: {', '.join(sorted(preds)) or 'none'}",
                    {**det, "name": head, "kind": "predicate"})
        return ("pddl_unsupported", f"{loc}: the parser cannot handle {expr}",
                f"declared as {preds[head]}; check the number and kind of its arguments", {**det, "name": head})
    m = re.match(r"Found invalid expression: ([^\s]+?)\.? From line: (\d+), col (\d+)", text)
    if m and NAME_RE.match(m.group(1)) and m.group(1) in ("nan", "inf", "infinity"):
        loc, det = where(int(m.group(2)), int(m.group(3)), m.group(1))
        return ("pddl_error", f"{loc}: {m.group(1)!r} is not a finite number (nor a declared object)",
                "numeric values must be finite numbers, e.g. 0, 2.5 or -1", {**det, "name": m.group(1)})
    if m and NAME_RE.match(m.group(1)):
        name = m.group(1)
        loc, det = where(int(m.group(2)), int(m.group(3)), name)
        in_domain = det.get("file") == "domain"
        return ("pddl_undeclared_name",
                f"{loc}: {name!r} is not a declared object" + (", constant or parameter" if in_domain else " or constant")
                + near(name, list(objects)),
                (f"make it a parameter (?{name}) of the action, or declare it in the domain's (:constants {name} - <type>)"
                 if in_domain else
                 f"declare it in the problem's (:objects {name} - <type>), or use a declared object: "
                 + (", ".join(sorted(objects)[:30]) or "none")),
                {**det, "name": name, "kind": "object"})
    m = re.match(r"Undefined name found: ([^\s]+?)\.?$", text)
    if m:
        name = m.group(1)
        owner = next((a for a in dom.actions if f"?{name}" in norm.domain[a.node.start:a.node.end]
                      and all(d.name.text != f"?{name}" for d in a.params)), None)
        if owner is not None or f"?{name}" in norm.domain:
            return ("pddl_undeclared_name",
                    f"domain PDDL: the variable ?{name}" + (f" in action {owner.name.text}" if owner else "")
                    + " is not one of the action's :parameters (nor bound by forall / exists)",
                    f"add ?{name} - <type> to the :parameters" + (f" of {owner.name.text}" if owner else "")
                    + ", or use one of its parameters"
                    + (f": {', '.join(d.name.text for d in owner.params)}" if owner and owner.params else ""),
                    {"file": "domain", "name": f"?{name}", "kind": "variable"})
        return ("pddl_undeclared_name", f"PDDL: {name!r} is not declared",
                "declare it (as an object, constant, predicate or parameter) or fix the spelling",
                {"name": name})
    m = re.match(r"The expression '([^'(]+)\(([^']*)\)' is not well-formed", text)
    if m:
        head, args = m.group(1), [a.strip() for a in m.group(2).split(",") if a.strip()]
        typed = ", ".join(f"{a} - {objects[a]}" for a in args if a in objects)
        if not typed:  # parameters: name the action that uses the expression with them
            for act in dom.actions:
                params = {d.name.text[1:]: d.type.text for d in act.params if isinstance(d.type, Atom)}
                if set(args) <= set(params) and f"({head} " in norm.domain[act.node.start:act.node.end]:
                    typed = f"in action {act.name.text}: " + ", ".join(f"?{a} - {params[a]}" for a in args)
                    break
        return ("pddl_type_error",
                f"PDDL: an argument of {head}({', '.join(args)}) has the wrong type"
                + (f" ({typed})" if typed else ""),
                f"{head} is declared as {preds.get(head, '(' + head + ' ...)')}: pass arguments of those types "
                "(or make the argument's type a subtype in :types)",
                {"name": head, "args": args})
    m = re.match(r"In FluentExp, fluent: ([^\s]+) has arity (\d+) but (\d+) parameters were passed", text)
    if m:
        head = m.group(1)
        return ("pddl_arity_error",
                f"PDDL: {head} takes {m.group(2)} argument(s), but an expression gives it {m.group(3)}",
                f"{head} is declared as {preds.get(head, '(' + head + ' ...)')}", {"name": head})
    return None
