"""Pass 1: the declarations. Limits, duplicates (a type declared under 'object' and under a parent
keeps the specific one; an object repeated as a domain constant is dropped), repeated parameter
names in predicate / function declarations (renamed), undeclared types (an error)."""

from __future__ import annotations

import itertools

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl.decls import Decl
from tapas_mcp.planning.pddl.normalize.base import Doc, Step, Tables, blank_decls, type_atoms, type_hint
from tapas_mcp.planning.pddl.sexpr import Atom

MAX_OBJECTS = 10_000
#: types, predicates, functions, actions: at most this many of each (the LLM+P domains have < 30)
MAX_DECLARATIONS = 2_000


def check_limits(doc: Doc, max_objects: int) -> Step:
    """Too many declarations or objects: a :class:`PDDLError`; a problem for another domain: a note."""
    dom, prob = doc.dom, doc.prob
    for what, items in (("types", dom.types), ("predicates", dom.predicates), ("functions", dom.functions),
                        ("actions", dom.actions)):
        if len(items) > MAX_DECLARATIONS:
            raise PDDLError(f"too many {what}: {len(items)} declared in the domain, the limit is {MAX_DECLARATIONS}",
                            hint="declare only what the actions use",
                            details={what: len(items), "limit": MAX_DECLARATIONS})
    step = Step()
    if prob is not None and prob.domain_name is not None and prob.domain_name.text != dom.name:
        step.notes.append(f"the problem is written for the domain {prob.domain_name.text!r} (its (:domain ...)), "
                          f"but the domain given is {dom.name!r}; it was read against {dom.name!r} - check that the "
                          "problem belongs to this domain")
    n_obj = len(dom.constants) + (len(prob.objects) if prob else 0)
    if n_obj > max_objects:
        raise PDDLError(f"too many objects: {n_obj} (constants + objects), the limit is {max_objects}",
                        hint="split the problem or abstract it", details={"objects": n_obj, "limit": max_objects})
    return step


def _types(doc: Doc, step: Step) -> tuple[dict[str, str], set[str]]:
    """(parent of each type, every type name); a repeated type keeps its specific declaration."""
    parent: dict[str, str] = {}
    type_names: set[str] = {"object"}
    seen: dict[str, Decl] = {}
    drop: list[Decl] = []
    for t in doc.dom.types:
        n = t.name.text
        par = t.type.text if isinstance(t.type, Atom) else "object"
        if n in seen:
            old = seen[n]
            old_par = old.type.text if isinstance(old.type, Atom) else "object"
            if old_par != "object" and par != "object" and old_par != par:
                raise doc.dsrc.err(f"type {n!r} is declared twice with different parents ({old_par!r} and {par!r})",
                                   t.name.start,
                                   hint="a type has exactly one parent; use (either ...) in parameters instead")
            keep, dropped = (t, old) if old_par == "object" else (old, t)
            drop.append(dropped)
            seen[n] = keep
            step.notes.append(f"type {n!r} is declared twice (under 'object' and under "
                              f"{max(old_par, par, key=lambda x: x != 'object')!r}); UP rejects repeated types, so "
                              "the more specific declaration was kept")
        else:
            seen[n] = t
    if drop:
        step.domain.extend(blank_decls(doc.dom.types, drop))
    for n, t in seen.items():
        type_names.add(n)
        if isinstance(t.type, Atom):
            parent[n] = t.type.text
            type_names.add(t.type.text)
    return parent, type_names


def _fluents(doc: Doc, step: Step) -> tuple[dict[str, Atom], dict[str, Atom]]:
    """Predicate and function names (each declared once); repeated parameter names renamed."""
    dsrc, dom = doc.dsrc, doc.dom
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
                step.domain.append((d.name.start, d.name.end, f"{v}-{n}"))
                renamed.append(f"{v}-{n}")
            seen_vars.add(v)
        if renamed:
            step.notes.append(f"{a.text} declares a parameter name more than once; the repeats were renamed "
                              f"({', '.join(renamed)}) because UP needs distinct names")
    return pred_names, func_names


def _objects(doc: Doc, step: Step) -> tuple[dict[str, Atom], dict[str, str], dict[str, str], list[Decl]]:
    """Action names, constant and object types (each declared once), objects repeated as constants."""
    dsrc, dom, psrc, prob = doc.dsrc, doc.dom, doc.psrc, doc.prob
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
    repeated: list[Decl] = []
    for o in prob.objects if prob else ():
        t = o.type.text if isinstance(o.type, Atom) else "object"
        if o.name.text in obj_types:
            raise psrc.err(f"object {o.name.text!r} is declared twice", o.name.start)
        if o.name.text in const_types:
            if const_types[o.name.text] != t:
                raise psrc.err(f"object {o.name.text!r} is already a domain constant of type "
                               f"{const_types[o.name.text]!r}", o.name.start)
            repeated.append(o)
            step.notes.append(f"object {o.name.text} is already a domain constant; its repeated declaration "
                              "in :objects was removed")
            continue
        obj_types[o.name.text] = t
    return action_names, const_types, obj_types, repeated


def declare(doc: Doc) -> tuple[Step, Tables, list[Decl]]:
    """The declared names (:class:`Tables`), this pass's edits and notes, and the problem objects
    repeated as domain constants (to blank out of ``:objects``)."""
    step = Step()
    parent, type_names = _types(doc, step)
    pred_names, func_names = _fluents(doc, step)
    action_names, const_types, obj_types, repeated = _objects(doc, step)
    dom, prob = doc.dom, doc.prob
    if prob:
        for t in type_atoms(prob.objects):
            if t.text not in type_names:
                raise doc.psrc.err(f"type {t.text!r} is not declared in the domain's :types", t.start,
                                   hint=type_hint(t.text, type_names))
    for t in itertools.chain(type_atoms(dom.constants), *(type_atoms(ds) for _, ds, _ in dom.predicates),
                             *(type_atoms(a.params) for a in dom.actions)):
        if t.text not in type_names:
            raise doc.dsrc.err(f"type {t.text!r} is not declared in :types", t.start, hint=type_hint(t.text, type_names))
    return step, Tables(parent, type_names, pred_names, func_names, action_names, const_types, obj_types), repeated
