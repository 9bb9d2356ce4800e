"""What the normaliser's passes share: the documents read, the declared names, the edits a pass
returns (:class:`Step`) and the layout-preserving text edits they become (:class:`Edits`)."""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

from tapas_mcp.planning.pddl.decls import QUANTIFIERS, Decl, DomainDecls, ProblemDecls
from tapas_mcp.planning.pddl.sexpr import NUMBER_RE, Atom, SList, Source

#: a text edit: replace ``text[start:end]`` by ``new``
Edit = tuple[int, int, str]
#: a classified atom of a formula: ("head" | "arg" | "type", atom)
Role = tuple[str, Atom]


@dataclass(frozen=True)
class Doc:
    """The domain (and the problem, when given) as read: sources and structure."""

    dsrc: Source
    dom: DomainDecls
    psrc: Source | None = None
    prob: ProblemDecls | None = None


@dataclass(frozen=True)
class Tables:
    """The names the domain and problem declare, per category (after the declarations pass)."""

    parent: dict[str, str]  # type -> its parent type
    type_names: set[str]
    pred_names: dict[str, Atom]
    func_names: dict[str, Atom]
    action_names: dict[str, Atom]
    const_types: dict[str, str]  # domain constant -> its type
    obj_types: dict[str, str]  # problem object -> its type (objects repeated as constants left out)

    def with_constants(self, names: Iterable[str]) -> "Tables":
        """These problem objects declared as domain constants instead (their types kept)."""
        names = set(names)
        return dataclasses.replace(
            self, const_types={**self.const_types, **{n: self.obj_types[n] for n in names}},
            obj_types={n: t for n, t in self.obj_types.items() if n not in names})


@dataclass
class Step:
    """What one pass returns: its edits of the domain and the problem text, and its notes."""

    domain: list[Edit] = field(default_factory=list)
    problem: list[Edit] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


class Edits:
    """Edits of one text, applied at once so that positions stay those of the text as read."""

    def __init__(self, text: str, edits: Iterable[Edit] = ()):
        self.text = text
        self.edits: list[Edit] = list(edits)

    def replace(self, start: int, end: int, new: str) -> None:
        self.edits.append((start, end, new))

    def apply(self) -> str:
        out = []
        pos = 0
        for start, end, new in sorted(self.edits, key=lambda e: (e[0], e[1])):
            if start < pos:  # overlapping edit (e.g. inside a replaced span): the outer one wins
                continue
            out.append(self.text[pos:start])
            out.append(new)
            pos = end
        out.append(self.text[pos:])
        return "".join(out)


def blank_decls(decls: list[Decl], drop: list[Decl]) -> list[Edit]:
    """Edits blanking out the names of ``drop`` (and '- type' of groups left empty), keeping positions."""
    ids = {id(d) for d in drop}
    out = [(d.name.start, d.name.end, " " * (d.name.end - d.name.start)) for d in drop]
    groups: dict[int, list[Decl]] = {}
    for d in decls:
        if d.dash is not None:
            groups.setdefault(id(d.dash), []).append(d)
    for members in groups.values():
        if all(id(m) in ids for m in members):
            dash, typ = members[0].dash, members[0].type
            out.append((dash.start, typ.end, " " * (typ.end - dash.start)))
    return out


def fresh(base: str, suffix: str, used: set[str]) -> str:
    """``base-suffix`` (or ``base-suffix2``, ...) not in ``used``; added to it."""
    cand = f"{base}-{suffix}"
    n = 2
    while cand in used:
        cand = f"{base}-{suffix}{n}"
        n += 1
    used.add(cand)
    return cand


def walk_formula(node: Any, out: list[Role]) -> None:
    """Classify the atoms of a formula: ('head', a) predicate/function/keyword heads, ('arg', a)
    object names (constants), ('type', a) types in quantifier variable lists."""
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, Atom):
            t = n.text
            if not t.startswith("?") and not NUMBER_RE.match(t):
                out.append(("arg", n))
            continue
        if not n.items:
            continue
        first = n.items[0]
        rest = n.items[1:]
        if isinstance(first, SList):  # e.g. a list of formulas in :init
            stack.extend(n.items)
            continue
        h = first.text
        out.append(("head", first))
        if h in QUANTIFIERS and rest and isinstance(rest[0], SList):
            for it in rest[0].items:
                if isinstance(it, SList):  # (either ...)
                    out.extend(("type", x) for x in it.items[1:] if isinstance(x, Atom))
                elif it.text != "-" and not it.text.startswith("?"):
                    out.append(("type", it))
            stack.extend(rest[1:])
        elif h in ("at", "over") and rest and isinstance(rest[0], Atom) and rest[0].text in ("start", "end", "all"):
            stack.extend(rest[1:])
        elif h in (":metric",) or (rest and isinstance(rest[0], Atom) and rest[0].text in ("minimize", "maximize")):
            stack.extend(rest[1:])
        else:
            stack.extend(rest)


def type_atoms(decls: list[Decl]) -> Iterator[Atom]:
    """The type names of a typed list (each alternative of an ``(either ...)``)."""
    for d in decls:
        if isinstance(d.type, Atom):
            yield d.type
        elif isinstance(d.type, SList):
            yield from (x for x in d.type.items[1:] if isinstance(x, Atom))


def near(name: str, known: list[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest known name, or ``""``."""
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def type_hint(name: str, known: Any) -> str:
    """The hint for an undeclared type: how to declare it, and the declared ones."""
    types = sorted(str(t) for t in known)
    return (f"declare it in (:types ... {name} - object){near(name, types)}; declared types: "
            + (", ".join(types[:30]) or "none"))


def formula_atoms(doc: Doc) -> tuple[list[Role], list[Role]]:
    """The classified atoms of the domain's formulas (actions, derived predicates' bodies, the rest)
    and of the problem's (init, goal, metric)."""
    dom_atoms: list[Role] = []
    for act in doc.dom.actions:
        for b in act.body:
            walk_formula(b, dom_atoms)
    for dv in doc.dom.derived:  # (:derived (p ?x - t) φ): the (p ...) is a declaration, not a formula
        for b in dv.items[2:]:
            walk_formula(b, dom_atoms)
    for f in doc.dom.other_formulas:
        walk_formula(f, dom_atoms)
    prob_atoms: list[Role] = []
    if doc.prob:
        for f in (*doc.prob.init, *doc.prob.formulas):
            walk_formula(f, prob_atoms)
    return dom_atoms, prob_atoms
