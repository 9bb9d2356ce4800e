"""Pass 3: names shared by different kinds of element. UP has ONE namespace for types, fluents,
actions and objects; PDDL keeps them apart (floortile's predicate and action ``up``). A clashing
predicate / function is renamed (``up-p``: it never appears in plans), a clashing type becomes
``name-t``, an object clashing with an action ``name-o`` (mapped back in plans)."""

from __future__ import annotations

from dataclasses import dataclass

from tapas_mcp.planning.pddl.decls import Decl, typed_list
from tapas_mcp.planning.pddl.normalize.base import Doc, Edit, Role, Step, Tables, fresh, type_atoms
from tapas_mcp.planning.pddl.sexpr import Atom, SList


@dataclass(frozen=True)
class Renames:
    """Original -> internal name, per kind; ``used``: every name taken (for later fresh names)."""

    fluents: dict[str, str]
    types: dict[str, str]
    objects: dict[str, str]
    used: frozenset[str]


def _choose(tables: Tables, step: Step) -> Renames:
    t = tables
    used = set(t.type_names) | set(t.pred_names) | set(t.func_names) | set(t.action_names) | set(t.const_types) \
        | set(t.obj_types)
    others_for_fluents = set(t.type_names) | set(t.action_names) | set(t.const_types) | set(t.obj_types)
    fluent_ren: dict[str, str] = {}
    for n in list(t.pred_names) + list(t.func_names):
        if n in others_for_fluents:
            fluent_ren[n] = fresh(n, "p", used)
            kinds = [k for k, s in (("action", t.action_names), ("type", t.type_names), ("constant", t.const_types),
                                    ("object", t.obj_types)) if n in s]
            step.notes.append(f"{'predicate' if n in t.pred_names else 'function'} {n!r} shares its name with "
                              f"{' and '.join('an ' + k if k[0] in 'aeio' else 'a ' + k for k in kinds)}; UP needs "
                              f"unique names, so it is called {fluent_ren[n]!r} internally (plans are unchanged)")
    type_ren: dict[str, str] = {}
    for n in sorted(t.type_names - {"object"}):
        if n in t.action_names or n in t.const_types or n in t.obj_types:
            type_ren[n] = fresh(n, "t", used)
            step.notes.append(f"type {n!r} shares its name with an action or object; it is called {type_ren[n]!r} "
                              "internally")
    obj_ren: dict[str, str] = {}
    for n in sorted(set(t.const_types) | set(t.obj_types)):
        if n in t.action_names:
            obj_ren[n] = fresh(n, "o", used)
            step.notes.append(f"object {n!r} shares its name with an action; it is called {obj_ren[n]!r} internally "
                              "and mapped back in plans")
    return Renames(fluent_ren, type_ren, obj_ren, frozenset(used))


def _in_formulas(ren: Renames, atoms: list[Role]) -> list[Edit]:
    out = []
    for role, a in atoms:
        table = {"head": ren.fluents, "arg": ren.objects, "type": ren.types}[role]
        if a.text in table:
            out.append((a.start, a.end, table[a.text]))
    return out


def _in_decls(ren: Renames, decls: list[Decl], table: dict[str, str] | None) -> list[Edit]:
    out = [(d.name.start, d.name.end, table[d.name.text]) for d in decls if table is not None and d.name.text in table]
    out += [(t.start, t.end, ren.types[t.text]) for t in type_atoms(decls) if t.text in ren.types]
    return out


def rename_clashes(doc: Doc, tables: Tables, dom_atoms: list[Role], prob_atoms: list[Role]) -> tuple[Step, Renames]:
    """This pass's edits and notes, and the renames (the types of action parameters are renamed by
    the action pass, :mod:`.either`)."""
    step = Step()
    ren = _choose(tables, step)
    dsrc, dom, prob = doc.dsrc, doc.dom, doc.prob
    step.domain += _in_formulas(ren, dom_atoms)
    for dv in dom.derived:  # derived heads are declarations of predicates
        if len(dv.items) > 1 and isinstance(dv.items[1], SList) and dv.items[1].items:
            h = dv.items[1].items[0]
            if isinstance(h, Atom) and h.text in ren.fluents:
                step.domain.append((h.start, h.end, ren.fluents[h.text]))
            step.domain += _in_decls(ren, typed_list(dsrc, dv.items[1].items[1:], ":derived", True), None)
    step.domain += _in_decls(ren, dom.types, ren.types)
    step.domain += _in_decls(ren, dom.constants, ren.objects)
    for a, decls, _ in (*dom.predicates, *dom.functions):
        if a.text in ren.fluents:
            step.domain.append((a.start, a.end, ren.fluents[a.text]))
        step.domain += _in_decls(ren, decls, None)
    if prob:
        step.problem += _in_formulas(ren, prob_atoms)
        step.problem += _in_decls(ren, prob.objects, ren.objects)
    return step, ren
