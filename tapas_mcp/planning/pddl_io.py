"""PDDL text in and out: input hygiene, normalisation, parsing to a UP problem, writing back.

Untrusted PDDL goes through three steps:

1. **Hygiene** (:mod:`tapas_mcp.planning.pddl.sexpr`, the one s-expression reader; the structure
   pass of :mod:`tapas_mcp.planning.pddl.decls`): size cap, no NUL bytes, strict UTF-8
   (a BOM is stripped), balanced parentheses, nesting depth <= :data:`MAX_DEPTH`, and (after the
   structure pass) at most ``max_objects`` objects + constants and at most
   :data:`MAX_DECLARATIONS` types, predicates, functions and actions each. All of this runs
   *before* UP's pyparsing grammar, which is recursive (60 levels -> ``RecursionError``),
   quadratic in the number of objects (50k objects ~ 1 min) and slow on huge declaration lists
   (10k unused predicates > 20 s).
2. **Normalisation** (:func:`normalize_pddl`): PDDL that is legal (or that a benchmark relies on)
   but that UP 1.3 rejects is rewritten, layout-preserving where possible (edits keep line numbers
   so UP's error positions still point at the user's lines), each rewrite explained in ``notes``:

   * everything is lower-cased (PDDL is case-insensitive; UP lower-cases too);
   * ``(either t1 t2)`` in a *predicate or function* parameter becomes the closest common supertype
     of t1 and t2 (UP types have one parent).  This is faithful: which atoms can become true is
     decided by action parameters, which keep their exact types, and the problem's init facts of
     that predicate are checked to use only t1/t2 objects.  ``either`` in an *action* parameter is
     expanded into one copy of the action per alternative (``name--t1``, ``name--t2``), mapped back
     to ``name`` in plans;
   * names shared by different kinds of element (UP has ONE namespace for types, fluents, actions
     and objects; PDDL keeps them apart), e.g. floortile's predicate and action ``up``: the
     predicate/function is renamed (``up-p``) because it never appears in plans; a clashing type
     becomes ``name-t``; an object clashing with an action becomes ``name-o`` and is mapped back;
   * names used as constants in the domain but declared only as problem objects (tyreworld's
     ``wrench``, ``jack``, ``pump``) are moved to a domain ``(:constants ...)`` with the type the
     problem gives them.
3. **Parsing** (:func:`parse_pddl`) with UP's ``PDDLReader`` in a quiet environment; every failure
   becomes :class:`tapas_mcp.errors.PDDLError` with a short message (line/column when known).

The :class:`NameMap` of a parsed problem (``names_of(problem)``) maps internal UP names back to the
original PDDL names, so plans are reported with the names the user wrote.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from typing import Any, Iterator

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl.decls import (
    NAME_RE,
    QUANTIFIERS,
    SUPPORTED_REQUIREMENTS,
    Decl,
    DomainDecls,
    ProblemDecls,
    ancestors,
    parse_domain,
    parse_problem,
    subtype,
    typed_list,
)
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES, MAX_DEPTH, NUMBER_RE, Atom, SList, Source, clean_text

__all__ = [
    "MAX_DEPTH",
    "MAX_OBJECTS",
    "MAX_DECLARATIONS",
    "DEFAULT_MAX_BYTES",
    "SUPPORTED_REQUIREMENTS",
    "NameMap",
    "NormalizedPDDL",
    "ParsedPDDL",
    "normalize_pddl",
    "parse_pddl",
    "load_pddl",
    "names_of",
    "write_pddl",
    "job_parse_pddl",
]

MAX_OBJECTS = 10_000
#: types, predicates, functions, actions: at most this many of each (the LLM+P domains have < 30)
MAX_DECLARATIONS = 2_000


def _walk_formula(node: Any, out: list[tuple[str, Atom]]) -> None:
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


def _type_atoms(decls: list[Decl]) -> Iterator[Atom]:
    for d in decls:
        if isinstance(d.type, Atom):
            yield d.type
        elif isinstance(d.type, SList):
            yield from (x for x in d.type.items[1:] if isinstance(x, Atom))


# ------------------------------------------------------------------------------------ name maps
@dataclass
class NameMap:
    """Internal (UP) names -> original PDDL names, for names the normaliser changed."""

    actions: dict[str, str] = field(default_factory=dict)
    objects: dict[str, str] = field(default_factory=dict)
    fluents: dict[str, str] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)

    def action(self, internal: str) -> str:
        return self.actions.get(internal, internal)

    def obj(self, internal: str) -> str:
        return self.objects.get(internal, internal)

    def internal_actions(self, original: str) -> list[str]:
        """Internal action names for an original name (several when ``either`` was expanded)."""
        found = [k for k, v in self.actions.items() if v == original]
        return found or [original]

    def internal_object(self, original: str) -> str:
        for k, v in self.objects.items():
            if v == original:
                return k
        return original

    def display(self, text: str) -> str:
        """Rewrite internal names in a message (e.g. a goal 'up-p(a, b)') to the original ones."""
        mapping = {**self.types, **self.fluents, **self.objects, **self.actions}
        if not mapping:
            return text
        pat = re.compile(r"(?<![\w-])(" + "|".join(re.escape(k) for k in sorted(mapping, key=len, reverse=True)) + r")(?![\w-])")
        return pat.sub(lambda m: mapping[m.group(1)], text)

    def to_dict(self) -> dict[str, dict[str, str]]:
        return {"actions": dict(self.actions), "objects": dict(self.objects),
                "fluents": dict(self.fluents), "types": dict(self.types)}

    @classmethod
    def from_dict(cls, data: dict | None) -> "NameMap":
        data = data or {}
        return cls(**{k: dict(data.get(k) or {}) for k in ("actions", "objects", "fluents", "types")})


@dataclass(frozen=True)
class NormalizedPDDL:
    """PDDL rewritten so UP can parse it; ``notes`` say what changed and why; ``names`` maps back."""

    domain: str
    problem: str | None
    notes: list[str] = field(default_factory=list)
    names: NameMap = field(default_factory=NameMap)


@dataclass(frozen=True)
class ParsedPDDL:
    problem: Any  # unified_planning.model.Problem
    normalized: NormalizedPDDL


class _Edits:
    def __init__(self, text: str):
        self.text = text
        self.edits: list[tuple[int, int, str]] = []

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


def _blank_decls(edits: _Edits, decls: list[Decl], drop: list[Decl]) -> None:
    """Blank out the names of ``drop`` (and '- type' of groups left empty), keeping positions."""
    ids = {id(d) for d in drop}
    for d in drop:
        edits.replace(d.name.start, d.name.end, " " * (d.name.end - d.name.start))
    groups: dict[int, list[Decl]] = {}
    for d in decls:
        if d.dash is not None:
            groups.setdefault(id(d.dash), []).append(d)
    for members in groups.values():
        if all(id(m) in ids for m in members):
            dash, typ = members[0].dash, members[0].type
            edits.replace(dash.start, typ.end, " " * (typ.end - dash.start))


def _fresh(base: str, suffix: str, used: set[str]) -> str:
    cand = f"{base}-{suffix}"
    n = 2
    while cand in used:
        cand = f"{base}-{suffix}{n}"
        n += 1
    used.add(cand)
    return cand


def normalize_pddl(domain: str | bytes, problem: str | bytes | None = None, *,
                   max_bytes: int = DEFAULT_MAX_BYTES, max_objects: int = MAX_OBJECTS) -> NormalizedPDDL:
    """Check and rewrite a domain (and optional problem) so that UP's PDDLReader accepts it.

    Raises :class:`PDDLError` for hostile or malformed input (see the module docstring for the
    rewrites and the limits). The returned texts are lower-cased and keep the original line
    numbers except where constants are added or actions expanded (said in ``notes``).
    """
    dsrc = Source(clean_text(domain, "domain", max_bytes), "domain")
    dom = parse_domain(dsrc)
    psrc = prob = None
    if problem is not None:
        psrc = Source(clean_text(problem, "problem", max_bytes), "problem")
        prob = parse_problem(psrc)

    for what, items in (("types", dom.types), ("predicates", dom.predicates), ("functions", dom.functions),
                        ("actions", dom.actions)):
        if len(items) > MAX_DECLARATIONS:
            raise PDDLError(f"too many {what}: {len(items)} declared in the domain, the limit is {MAX_DECLARATIONS}",
                            hint="declare only what the actions use",
                            details={what: len(items), "limit": MAX_DECLARATIONS})

    notes: list[str] = []
    names = NameMap()
    if prob is not None and prob.domain_name is not None and prob.domain_name.text != dom.name:
        notes.append(f"the problem is written for the domain {prob.domain_name.text!r} (its (:domain ...)), "
                     f"but the domain given is {dom.name!r}; it was read against {dom.name!r} - check that the "
                     "problem belongs to this domain")
    n_obj = len(dom.constants) + (len(prob.objects) if prob else 0)
    if n_obj > max_objects:
        raise PDDLError(f"too many objects: {n_obj} (constants + objects), the limit is {max_objects}",
                        hint="split the problem or abstract it", details={"objects": n_obj, "limit": max_objects})

    # ---- declared names per category; duplicates
    dedits = _Edits(dsrc.text)
    pedits = _Edits(psrc.text) if psrc else None
    parent: dict[str, str] = {}
    type_names: set[str] = {"object"}
    seen_type: dict[str, Decl] = {}
    drop_types: list[Decl] = []
    for t in dom.types:
        n = t.name.text
        par = t.type.text if isinstance(t.type, Atom) else "object"
        if n in seen_type:
            old = seen_type[n]
            old_par = old.type.text if isinstance(old.type, Atom) else "object"
            if old_par != "object" and par != "object" and old_par != par:
                raise dsrc.err(f"type {n!r} is declared twice with different parents ({old_par!r} and {par!r})",
                               t.name.start, hint="a type has exactly one parent; use (either ...) in parameters instead")
            keep, drop = (t, old) if old_par == "object" else (old, t)
            drop_types.append(drop)
            seen_type[n] = keep
            notes.append(f"type {n!r} is declared twice (under 'object' and under "
                         f"{max(old_par, par, key=lambda x: x != 'object')!r}); UP rejects repeated types, so the "
                         "more specific declaration was kept")
        else:
            seen_type[n] = t
    if drop_types:
        _blank_decls(dedits, dom.types, drop_types)
    for n, t in seen_type.items():
        type_names.add(n)
        if isinstance(t.type, Atom):
            parent[n] = t.type.text
            type_names.add(t.type.text)
    pred_names: dict[str, Atom] = {}
    for a, _, _ in dom.predicates:
        if a.text in pred_names:
            raise dsrc.err(f"predicate {a.text!r} is declared twice", a.start)
        pred_names[a.text] = a
    func_names: dict[str, Atom] = {}
    for a, _, _ in dom.functions:
        if a.text in func_names or a.text in pred_names:
            raise dsrc.err(f"{a.text!r} is declared twice (as a function, or as a predicate and a function)", a.start)
        func_names[a.text] = a
    for a, decls, _ in (*dom.predicates, *dom.functions):
        # (in ?obj ?obj) is legal PDDL (a declaration's variable names carry no meaning: IPC 2000
        # logistics); UP keeps one parameter per name, so later repeats get fresh names
        taken = {d.name.text for d in decls}
        seen_vars: set[str] = set()
        renamed = []
        for d in decls:
            v = d.name.text
            if v in seen_vars:
                n = 2
                while f"{v}-{n}" in taken:
                    n += 1
                taken.add(f"{v}-{n}")
                dedits.replace(d.name.start, d.name.end, f"{v}-{n}")
                renamed.append(f"{v}-{n}")
            seen_vars.add(v)
        if renamed:
            notes.append(f"{a.text} declares a parameter name more than once; the repeats were renamed "
                         f"({', '.join(renamed)}) because UP needs distinct names")
    action_names: dict[str, Atom] = {}
    for act in dom.actions:
        if act.name.text in action_names:
            raise dsrc.err(f"action {act.name.text!r} is defined twice", act.name.start)
        action_names[act.name.text] = act.name
    const_types: dict[str, str] = {}
    for c in dom.constants:
        if c.name.text in const_types:
            raise dsrc.err(f"constant {c.name.text!r} is declared twice", c.name.start)
        const_types[c.name.text] = c.type.text if isinstance(c.type, Atom) else "object"
    obj_types: dict[str, str] = {}
    drop_objects: list[Decl] = []
    if prob:
        for o in prob.objects:
            t = o.type.text if isinstance(o.type, Atom) else "object"
            if o.name.text in obj_types:
                raise psrc.err(f"object {o.name.text!r} is declared twice", o.name.start)
            if o.name.text in const_types:
                if const_types[o.name.text] != t:
                    raise psrc.err(f"object {o.name.text!r} is already a domain constant of type "
                                   f"{const_types[o.name.text]!r}", o.name.start)
                drop_objects.append(o)
                notes.append(f"object {o.name.text} is already a domain constant; its repeated declaration "
                             "in :objects was removed")
                continue
            obj_types[o.name.text] = t
        for t in itertools.chain(_type_atoms(prob.objects)):
            if t.text not in type_names:
                raise psrc.err(f"type {t.text!r} is not declared in the domain's :types", t.start,
                               hint=_type_hint(t.text, type_names))
    for t in itertools.chain(_type_atoms(dom.constants), *(_type_atoms(ds) for _, ds, _ in dom.predicates),
                             *(_type_atoms(a.params) for a in dom.actions)):
        if t.text not in type_names:
            raise dsrc.err(f"type {t.text!r} is not declared in :types", t.start, hint=_type_hint(t.text, type_names))


    # ---- formula atoms of the domain
    dom_atoms: list[tuple[str, Atom]] = []
    act_atoms: dict[int, list[tuple[str, Atom]]] = {}
    for act in dom.actions:
        lst: list[tuple[str, Atom]] = []
        for b in act.body:
            _walk_formula(b, lst)
        act_atoms[id(act)] = lst
        dom_atoms.extend(lst)
    for dv in dom.derived:  # (:derived (p ?x - t) φ): the (p ...) is a declaration, handled below
        for b in dv.items[2:]:
            _walk_formula(b, dom_atoms)
    for f in dom.other_formulas:
        _walk_formula(f, dom_atoms)
    prob_atoms: list[tuple[str, Atom]] = []
    if prob:
        for f in (*prob.init, *prob.formulas):
            _walk_formula(f, prob_atoms)

    # ---- undeclared constants used in the domain (tyreworld): move problem objects to :constants
    undeclared: dict[str, Atom] = {}
    for role, a in dom_atoms:
        if role == "arg" and a.text not in const_types and a.text not in undeclared:
            undeclared[a.text] = a
    if undeclared:
        missing = [n for n in undeclared if n not in obj_types]
        if missing:
            a = undeclared[missing[0]]
            where = next((act.name.text for act in dom.actions
                          if act.node.start <= a.start < act.node.end), None)
            raise dsrc.err(f"{a.text!r} is used as a constant" + (f" in action {where}" if where else "")
                           + " but is neither a parameter (?var) nor declared in (:constants ...)", a.start,
                           hint=f"declare it: (:constants {a.text} - <type>), or make it a parameter ?{a.text}")
        by_type: dict[str, list[str]] = {}
        for n in undeclared:
            by_type.setdefault(obj_types[n], []).append(n)
        for o in prob.objects:
            if o.name.text in undeclared:
                drop_objects.append(o)
                const_types[o.name.text] = obj_types.pop(o.name.text)
        decl = " ".join(f"{' '.join(ns)} - {t}" for t, ns in by_type.items())
        if dom.constants_node is not None:
            dedits.replace(dom.constants_node.end - 1, dom.constants_node.end - 1, " " + decl)
        else:
            anchor = dom.types_node or dom.predicates_node
            if anchor is not None and anchor is dom.types_node:
                dedits.replace(anchor.end, anchor.end, f" (:constants {decl})")
            elif anchor is not None:
                dedits.replace(anchor.start, anchor.start, f"(:constants {decl}) ")
            else:
                dedits.replace(dom.root.end - 1, dom.root.end - 1, f" (:constants {decl})")
        notes.append(f"the domain uses {', '.join(undeclared)} as constants without declaring them (only the problem "
                     f"declares them, as objects); they were moved from the problem's :objects to the domain's "
                     f"(:constants {decl})")
        if not any(r.text in (":typing", ":adl") for r in dom.requirements) and by_type.keys() - {"object"}:
            pass  # UP accepts types without :typing

    if drop_objects:
        _blank_decls(pedits, prob.objects, drop_objects)

    # ---- name clashes (UP: one namespace for types, fluents, actions, objects)
    used = set(type_names) | set(pred_names) | set(func_names) | set(action_names) | set(const_types) | set(obj_types)
    others_for_fluents = set(type_names) | set(action_names) | set(const_types) | set(obj_types)
    fluent_ren: dict[str, str] = {}
    for n in list(pred_names) + list(func_names):
        if n in others_for_fluents:
            fluent_ren[n] = _fresh(n, "p", used)
            kinds = [k for k, s in (("action", action_names), ("type", type_names), ("constant", const_types),
                                    ("object", obj_types)) if n in s]
            notes.append(f"{'predicate' if n in pred_names else 'function'} {n!r} shares its name with "
                         f"{' and '.join('an ' + k if k[0] in 'aeio' else 'a ' + k for k in kinds)}; UP needs unique "
                         f"names, so it is called {fluent_ren[n]!r} internally (plans are unchanged)")
    type_ren: dict[str, str] = {}
    for n in sorted(type_names - {"object"}):
        if n in action_names or n in const_types or n in obj_types:
            type_ren[n] = _fresh(n, "t", used)
            notes.append(f"type {n!r} shares its name with an action or object; it is called {type_ren[n]!r} internally")
    obj_ren: dict[str, str] = {}
    for n in sorted(set(const_types) | set(obj_types)):
        if n in action_names:
            obj_ren[n] = _fresh(n, "o", used)
            notes.append(f"object {n!r} shares its name with an action; it is called {obj_ren[n]!r} internally and "
                         "mapped back in plans")
    names.fluents.update({v: k for k, v in fluent_ren.items()})
    names.types.update({v: k for k, v in type_ren.items()})
    names.objects.update({v: k for k, v in obj_ren.items()})

    def rename(edits: _Edits, atoms: list[tuple[str, Atom]]) -> None:
        for role, a in atoms:
            if role == "head" and a.text in fluent_ren:
                edits.replace(a.start, a.end, fluent_ren[a.text])
            elif role == "arg" and a.text in obj_ren:
                edits.replace(a.start, a.end, obj_ren[a.text])
            elif role == "type" and a.text in type_ren:
                edits.replace(a.start, a.end, type_ren[a.text])

    def rename_decls(edits: _Edits, decls: list[Decl], table: dict[str, str] | None) -> None:
        for dcl in decls:
            if table is not None and dcl.name.text in table:
                edits.replace(dcl.name.start, dcl.name.end, table[dcl.name.text])
        for t in _type_atoms(decls):
            if t.text in type_ren:
                edits.replace(t.start, t.end, type_ren[t.text])

    rename(dedits, dom_atoms)
    for dv in dom.derived:  # derived heads are declarations of predicates
        if len(dv.items) > 1 and isinstance(dv.items[1], SList) and dv.items[1].items:
            h = dv.items[1].items[0]
            if isinstance(h, Atom) and h.text in fluent_ren:
                dedits.replace(h.start, h.end, fluent_ren[h.text])
            rename_decls(dedits, typed_list(dsrc, dv.items[1].items[1:], ":derived", True), None)
    rename_decls(dedits, dom.types, type_ren)
    rename_decls(dedits, dom.constants, obj_ren)
    for a, decls, _ in (*dom.predicates, *dom.functions):
        if a.text in fluent_ren:
            dedits.replace(a.start, a.end, fluent_ren[a.text])
        rename_decls(dedits, decls, None)
    if prob:
        rename(pedits, prob_atoms)
        rename_decls(pedits, prob.objects, obj_ren)
    # types of parameters of actions are renamed in the action pass below

    # ---- (either ...) in predicate / function parameters: closest common supertype
    widened: dict[str, list[tuple[int, set[str]]]] = {}
    for a, decls, _ in (*dom.predicates, *dom.functions):
        for i, dcl in enumerate(decls):
            if isinstance(dcl.type, SList):
                alts = [x.text for x in dcl.type.items[1:]]
                chains = [ancestors(t, parent) for t in alts]
                common = next(t for t in chains[0] if all(t in c for c in chains[1:]))
                dedits.replace(dcl.type.start, dcl.type.end, type_ren.get(common, common))
                widened.setdefault(a.text, []).append((i, set(alts)))
                notes.append(f"{a.text}: parameter {dcl.name.text} has type (either {' '.join(alts)}); UP needs one type "
                             f"per parameter, so it is {common!r}, their closest common supertype (faithful: actions "
                             f"keep their exact parameter types, and init facts were checked to use only "
                             f"{'/'.join(alts)} objects)")
    if widened and prob:
        all_types = {**const_types, **obj_types}
        for f in prob.init:
            if isinstance(f, SList) and f.head() in widened:
                args = f.items[1:]
                for i, alts in widened[f.head()]:
                    if i < len(args) and isinstance(args[i], Atom) and args[i].text in all_types:
                        ot = all_types[args[i].text]
                        if not any(subtype(ot, t, parent) for t in alts):
                            raise psrc.err(f"{args[i].text!r} has type {ot!r}, but argument {i + 1} of "
                                           f"{f.head()} must be one of {', '.join(sorted(alts))}", args[i].start)

    # ---- actions: parameter type renames and (either ...) expansion
    appended: list[str] = []
    for act in dom.actions:
        either_params = [d for d in act.params if isinstance(d.type, SList)]
        if not either_params:
            for t in _type_atoms(act.params):
                if t.text in type_ren:
                    dedits.replace(t.start, t.end, type_ren[t.text])
            continue
        alts_lists = [[x.text for x in d.type.items[1:]] for d in either_params]
        copies = []
        for combo in itertools.product(*alts_lists):
            sub = _Edits(dsrc.text)
            # collect inner edits already planned inside the action and replay them on the copy
            for s, e, new in dedits.edits:
                if act.node.start <= s and e <= act.node.end:
                    sub.replace(s, e, new)
            iname = _fresh(act.name.text, "-".join(combo), used).replace(f"{act.name.text}-", f"{act.name.text}--", 1)
            used.add(iname)
            sub.replace(act.name.start, act.name.end, iname)
            for dcl, t in zip(either_params, combo):
                sub.replace(dcl.type.start, dcl.type.end, type_ren.get(t, t))
            for t in _type_atoms([d for d in act.params if not isinstance(d.type, SList)]):
                if t.text in type_ren:
                    sub.replace(t.start, t.end, type_ren[t.text])
            full = sub.apply()
            shift = len(full) - len(dsrc.text)
            copies.append(full[act.node.start: act.node.end + shift])
            names.actions[iname] = act.name.text
        dedits.edits = [e for e in dedits.edits if not (act.node.start <= e[0] and e[1] <= act.node.end)]
        dedits.replace(act.node.start, act.node.end, copies[0])
        appended.extend(copies[1:])
        notes.append(f"action {act.name.text}: (either ...) parameter types; it was expanded into "
                     f"{len(copies)} actions, one per type ({', '.join(k for k, v in names.actions.items() if v == act.name.text)}),"
                     f" mapped back to {act.name.text!r} in plans")
    if appended:
        dedits.replace(dom.root.end - 1, dom.root.end - 1, "\n" + "\n".join(appended) + "\n")

    dtext = dedits.apply()
    ptext = pedits.apply() if pedits else None
    # lower-case the untouched text too (PDDL is case-insensitive; edits are lower-case already)
    dtext = dtext.lower()
    ptext = ptext.lower() if ptext is not None else None
    return NormalizedPDDL(dtext, ptext, notes, names)


# ---------------------------------------------------------------------------------------- parse
_NAMES_ATTR = "_tapas_pddl_names"


def names_of(problem: Any) -> NameMap:
    """The :class:`NameMap` attached to a problem parsed by :func:`parse_pddl` (empty otherwise)."""
    return getattr(problem, _NAMES_ATTR, None) or NameMap()


def _up_error(exc: BaseException, norm: NormalizedPDDL) -> PDDLError:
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


def _type_hint(name: str, known: Any) -> str:
    types = sorted(str(t) for t in known)
    return (f"declare it in (:types ... {name} - object){_near(name, types)}; declared types: "
            + (", ".join(types[:30]) or "none"))


def _near(name: str, known: list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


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
                    f"{loc}: {expr} uses {head!r}, which is not a declared predicate or function{_near(head, list(preds))}",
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
                + _near(name, list(objects)),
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


def load_pddl(domain: str | bytes, problem: str | bytes | None = None, *, max_bytes: int = DEFAULT_MAX_BYTES,
              max_objects: int = MAX_OBJECTS, env: Any = None) -> ParsedPDDL:
    """Normalise and parse; returns the UP problem together with the :class:`NormalizedPDDL`."""
    from tapas_mcp.planning._up import quiet_env
    from unified_planning.io import PDDLReader

    norm = normalize_pddl(domain, problem, max_bytes=max_bytes, max_objects=max_objects)
    reader = PDDLReader(env if env is not None else quiet_env())
    try:
        up_problem = reader.parse_problem_string(norm.domain, norm.problem)
    except PDDLError:
        raise
    except Exception as exc:  # pyparsing, UP definition/type errors, RecursionError, ...
        raise _up_error(exc, norm) from None
    setattr(up_problem, _NAMES_ATTR, norm.names)
    return ParsedPDDL(up_problem, norm)


def parse_pddl(domain: str | bytes, problem: str | bytes | None = None, *, max_bytes: int = DEFAULT_MAX_BYTES,
               max_objects: int = MAX_OBJECTS, env: Any = None) -> Any:
    """Parse PDDL (after :func:`normalize_pddl`) into a ``unified_planning.model.Problem``.

    Raises :class:`PDDLError` with a short, LLM-readable message. Without ``problem`` an
    incomplete problem (domain only) is returned. Use :func:`names_of` for the name mapping.
    """
    return load_pddl(domain, problem, max_bytes=max_bytes, max_objects=max_objects, env=env).problem


def write_pddl(problem: Any) -> tuple[str, str]:
    """(domain_text, problem_text) of a UP problem, via UP's PDDLWriter (internal names)."""
    from tapas_mcp.planning._up import silence
    from unified_planning.io import PDDLWriter

    silence(problem.environment)
    w = PDDLWriter(problem)
    return w.get_domain(), w.get_problem()


def job_parse_pddl(payload: dict) -> dict:
    """Sandbox job ``parse_pddl``: ``{"domain", "problem"?, "max_bytes"?}`` ->
    ``{"summary": ModelSummary json, "domain", "problem", "notes", "names"}`` or ``{"error": ErrorInfo json}``."""
    try:
        parsed = load_pddl(payload["domain"], payload.get("problem"),
                           max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
    except PDDLError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    from tapas_mcp.planning.model import summarize

    from tapas_mcp.planning.analysis import goals_hold_initially

    norm = parsed.normalized
    notes = list(norm.notes)
    if payload.get("problem") is not None and goals_hold_initially(parsed.problem):
        notes.append("the goal already holds in the initial state, so the empty plan solves the problem "
                     "(check that the goal describes the desired final state, not the current one)")
    return {"summary": summarize(parsed.problem).model_dump(mode="json"), "domain": norm.domain,
            "problem": norm.problem, "notes": notes, "names": norm.names.to_dict()}
