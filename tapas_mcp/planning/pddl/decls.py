"""The structure pass over a PDDL domain / problem tree: sections, typed lists, declarations.

Strict: a malformed section, a bad name (PDDL names start with a letter and hold letters, digits,
``-`` and ``_``) or an unsupported requirement is a :class:`tapas_mcp.errors.PDDLError` pointing at
the line. :func:`parse_domain` / :func:`parse_problem` read one file each through
:func:`tapas_mcp.planning.pddl.sexpr.read_define`; :func:`typed_list` reads ``a b - t c - (either x y)``;
:func:`subtype` answers "is type t an ``of``?" over a ``parent`` table.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from tapas_mcp.planning.pddl.sexpr import Atom, SList, Source, read_define

__all__ = ["FORMULA_KEYWORDS", "NAME_RE", "QUANTIFIERS", "SUPPORTED_REQUIREMENTS", "ActionDecl", "Decl",
           "DomainDecls", "ProblemDecls", "ancestors", "check_name", "conjuncts", "decl_type", "keyword_args",
           "parse_domain", "parse_problem", "subtype", "typed_list"]

#: the requirement flags UP 1.3's PDDL grammar accepts
SUPPORTED_REQUIREMENTS = frozenset(
    ":strips :typing :negative-preconditions :disjunctive-preconditions :equality "
    ":existential-preconditions :universal-preconditions :quantified-preconditions "
    ":conditional-effects :fluents :numeric-fluents :adl :durative-actions :duration-inequalities "
    ":timed-initial-literals :timed-initial-effects :action-costs :hierarchy :method-preconditions "
    ":constraints :contingent :preferences :time :continuous-effects".split()
)
NAME_RE = re.compile(r"^[a-z][a-z0-9_-]*$")
QUANTIFIERS = frozenset({"forall", "exists"})
#: formula keywords: the head of a (sub)formula that is not a predicate or function
FORMULA_KEYWORDS = QUANTIFIERS | frozenset(
    "and or not imply when preference = < > <= >= + - * / increase decrease assign scale-up scale-down always "
    "sometime within at-most-once sometime-after sometime-before always-within hold-during hold-after".split())


@dataclass
class Decl:
    name: Atom
    type: Any  # Atom | SList (either) | None
    dash: Atom | None = None


@dataclass
class ActionDecl:
    node: SList
    name: Atom
    params: list[Decl]
    body: list  # formula nodes (precondition, effect, condition, duration)


@dataclass
class DomainDecls:
    src: Source
    root: SList
    name: str = ""
    requirements: list[Atom] = field(default_factory=list)
    types: list[Decl] = field(default_factory=list)
    types_node: SList | None = None
    constants: list[Decl] = field(default_factory=list)
    constants_node: SList | None = None
    predicates: list[tuple[Atom, list[Decl], SList]] = field(default_factory=list)
    functions: list[tuple[Atom, list[Decl], SList]] = field(default_factory=list)
    actions: list[ActionDecl] = field(default_factory=list)
    derived: list[SList] = field(default_factory=list)
    other_formulas: list = field(default_factory=list)
    predicates_node: SList | None = None


@dataclass
class ProblemDecls:
    src: Source
    root: SList
    objects: list[Decl] = field(default_factory=list)
    objects_node: SList | None = None
    init: list = field(default_factory=list)
    formulas: list = field(default_factory=list)  # goal, constraints, metric
    domain_name: Atom | None = None  # (:domain NAME)


def typed_list(src: Source, items: list, what: str, variables: bool) -> list[Decl]:
    """Parse ``a b - t c - (either x y) d`` (names or ``?vars``)."""
    out: list[Decl] = []
    pending: list[Atom] = []
    i = 0
    while i < len(items):
        it = items[i]
        if isinstance(it, Atom) and it.text == "-":
            if i + 1 >= len(items):
                raise src.err(f"'-' without a type in {what}", it.start)
            typ = items[i + 1]
            if isinstance(typ, SList):
                if typ.head() != "either" or len(typ.items) < 2 or not all(isinstance(x, Atom) for x in typ.items[1:]):
                    raise src.err(f"bad type in {what}: expected a type name or (either t1 t2 ...)", typ.start)
                for x in typ.items[1:]:
                    check_name(src, x, "type")
            else:
                check_name(src, typ, "type")
            if not pending:
                raise src.err(f"type without names before it in {what}", it.start)
            out.extend(Decl(p, typ, it) for p in pending)
            pending = []
            i += 2
            continue
        if isinstance(it, SList):
            raise src.err(f"unexpected '(' in {what}", it.start)
        if variables:
            if not it.text.startswith("?"):
                raise src.err(f"expected a ?variable in {what}, got {it.text[:40]!r}", it.start)
            check_name(src, Atom(it.text[1:], it.start + 1, it.end), "variable")
        else:
            check_name(src, it, what)
        pending.append(it)
        i += 1
    out.extend(Decl(p, None) for p in pending)
    return out


def _one_type(src: Source, decls: list[Decl], where: str) -> list[Decl]:
    """``decls`` when none has an ``(either ...)`` type (refused ``where``)."""
    for d in decls:
        if isinstance(d.type, SList):
            raise src.err(f"(either ...) is not allowed {where}", d.type.start)
    return decls


def check_name(src: Source, atom: Atom, what: str) -> None:
    if not NAME_RE.match(atom.text):
        raise src.err(f"invalid {what} name {atom.text[:60]!r}: PDDL names start with a letter and contain only "
                      "letters, digits, '-' and '_'", atom.start)


def keyword_args(src: Source, node: SList, start: int, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    items = node.items
    i = start
    while i < len(items):
        k = items[i]
        if not isinstance(k, Atom) or not k.text.startswith(":"):
            raise src.err(f"expected a :keyword in {what}", k.start)
        if i + 1 >= len(items):
            raise src.err(f"{k.text} has no value in {what}", k.start)
        out[k.text] = items[i + 1]
        i += 2
    return out


def parse_domain(src: Source) -> DomainDecls:
    root = read_define(src)
    d = DomainDecls(src, root)
    items = root.items
    if len(items) < 2 or not isinstance(items[1], SList) or items[1].head() != "domain" or len(items[1].items) != 2:
        raise src.err("expected (define (domain NAME) ...)", root.start,
                      hint="a problem file was maybe sent as the domain" if len(items) > 1 and isinstance(items[1], SList)
                      and items[1].head() == "problem" else None)
    d.name = items[1].items[1].text
    for sec in items[2:]:
        if not isinstance(sec, SList) or not sec.head() or not sec.head().startswith(":"):
            raise src.err("expected a (:section ...) in the domain", sec.start)
        h = sec.head()
        if h == ":requirements":
            for r in sec.items[1:]:
                if not isinstance(r, Atom) or r.text not in SUPPORTED_REQUIREMENTS:
                    raise src.err(f"unknown or unsupported requirement {getattr(r, 'text', '(...)')!r}", r.start,
                                  hint="supported: " + " ".join(sorted(SUPPORTED_REQUIREMENTS)))
                d.requirements.append(r)
        elif h == ":types":
            d.types_node = sec
            d.types = _one_type(src, typed_list(src, sec.items[1:], ":types", False), "as a parent type in :types")
        elif h == ":constants":
            d.constants_node = sec
            d.constants = typed_list(src, sec.items[1:], ":constants", False)
        elif h == ":predicates":
            d.predicates_node = sec
            for p in sec.items[1:]:
                if not isinstance(p, SList) or not p.items or not isinstance(p.items[0], Atom):
                    raise src.err("expected (predicate-name ?arg - type ...) in :predicates", p.start)
                check_name(src, p.items[0], "predicate")
                d.predicates.append((p.items[0], typed_list(src, p.items[1:], f"predicate {p.items[0].text}", True), p))
        elif h == ":functions":
            fitems = sec.items[1:]
            i = 0
            while i < len(fitems):
                f = fitems[i]
                if isinstance(f, Atom) and f.text == "-":
                    i += 2  # '- number' return type
                    continue
                if not isinstance(f, SList) or not f.items or not isinstance(f.items[0], Atom):
                    raise src.err("expected (function-name ?arg - type ...) in :functions", f.start)
                check_name(src, f.items[0], "function")
                d.functions.append((f.items[0], typed_list(src, f.items[1:], f"function {f.items[0].text}", True), f))
                i += 1
        elif h in (":action", ":durative-action", ":process", ":event"):
            if len(sec.items) < 2 or not isinstance(sec.items[1], Atom):
                raise src.err(f"{h} needs a name", sec.start)
            check_name(src, sec.items[1], "action")
            kw = keyword_args(src, sec, 2, f"{h} {sec.items[1].text}")
            params = kw.get(":parameters")
            if params is not None and not isinstance(params, SList):
                raise src.err(":parameters must be a list (?x - type ...)", params.start)
            decls = typed_list(src, params.items, f":parameters of {sec.items[1].text}", True) if params else []
            body = [v for k, v in kw.items() if k != ":parameters"]
            d.actions.append(ActionDecl(sec, sec.items[1], decls, body))
        elif h == ":derived":
            d.derived.append(sec)
        else:
            d.other_formulas.extend(sec.items[1:])
    return d


def parse_problem(src: Source) -> ProblemDecls:
    root = read_define(src)
    p = ProblemDecls(src, root)
    items = root.items
    if len(items) < 2 or not isinstance(items[1], SList) or items[1].head() != "problem":
        raise src.err("expected (define (problem NAME) (:domain NAME) ...)", root.start,
                      hint="a domain file was maybe sent as the problem" if len(items) > 1 and isinstance(items[1], SList)
                      and items[1].head() == "domain" else None)
    for sec in items[2:]:
        if not isinstance(sec, SList) or not sec.head() or not sec.head().startswith(":"):
            raise src.err("expected a (:section ...) in the problem", sec.start)
        h = sec.head()
        if h == ":objects":
            p.objects_node = sec
            p.objects = _one_type(src, typed_list(src, sec.items[1:], ":objects", False),
                                  "for objects: give each object one type")
        elif h == ":init":
            p.init = sec.items[1:]
        elif h == ":domain":
            if len(sec.items) != 2 or not isinstance(sec.items[1], Atom):
                raise src.err("expected (:domain NAME)", sec.start)
            p.domain_name = sec.items[1]
        elif h == ":requirements":
            pass
        else:
            p.formulas.extend(sec.items[1:])
    if not any(isinstance(s, SList) and s.head() == ":goal" for s in items[2:]):
        raise src.err("the problem has no (:goal ...)", root.start)
    return p


def conjuncts(node: Any) -> list[Any]:
    """The conjuncts of a formula, nested ``(and ...)`` flattened, in order (``(and a (and b c))`` -> a, b, c)."""
    out: list[Any] = []
    todo = [node]
    while todo:
        n = todo.pop(0)
        if isinstance(n, SList) and n.head() == "and":
            todo[0:0] = n.items[1:]
        else:
            out.append(n)
    return out


def decl_type(decl: Decl) -> list[str] | None:
    """The type names a declaration allows: ``[t]``, the members of ``(either t1 t2)``, or None (untyped)."""
    if decl.type is None:
        return None
    if isinstance(decl.type, Atom):
        return [decl.type.text]
    return [x.text for x in decl.type.items[1:] if isinstance(x, Atom)]


def ancestors(t: str, parent: dict[str, str]) -> list[str]:
    chain = [t]
    seen = {t}
    while chain[-1] in parent and parent[chain[-1]] not in seen:
        chain.append(parent[chain[-1]])
        seen.add(chain[-1])
    if chain[-1] != "object":
        chain.append("object")
    return chain


def subtype(t: str, of: str, parent: dict[str, str]) -> bool:
    return of in ancestors(t, parent)
