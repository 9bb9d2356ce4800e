"""Pass 2: names the domain uses as constants but only the problem declares, as objects
(tyreworld's ``wrench``, ``jack``, ``pump``), move to a domain ``(:constants ...)`` with the type the
problem gives them. A name declared nowhere is an error."""

from __future__ import annotations

from tapas_mcp.planning.pddl.normalize.base import Doc, Role, Step, Tables
from tapas_mcp.planning.pddl.sexpr import Atom


def move_constants(doc: Doc, tables: Tables, dom_atoms: list[Role]) -> tuple[Step, list[str]]:
    """This pass's edits and notes, and the object names it moved to the domain's constants."""
    dsrc, dom = doc.dsrc, doc.dom
    undeclared: dict[str, Atom] = {}
    for role, a in dom_atoms:
        if role == "arg" and a.text not in tables.const_types and a.text not in undeclared:
            undeclared[a.text] = a
    step = Step()
    if not undeclared:
        return step, []
    missing = [n for n in undeclared if n not in tables.obj_types]
    if missing:
        a = undeclared[missing[0]]
        where = next((act.name.text for act in dom.actions if act.node.start <= a.start < act.node.end), None)
        raise dsrc.err(f"{a.text!r} is used as a constant" + (f" in action {where}" if where else "")
                       + " but is neither a parameter (?var) nor declared in (:constants ...)", a.start,
                       hint=f"declare it: (:constants {a.text} - <type>), or make it a parameter ?{a.text}")
    by_type: dict[str, list[str]] = {}
    for n in undeclared:
        by_type.setdefault(tables.obj_types[n], []).append(n)
    decl = " ".join(f"{' '.join(ns)} - {t}" for t, ns in by_type.items())
    if dom.constants_node is not None:
        step.domain.append((dom.constants_node.end - 1, dom.constants_node.end - 1, " " + decl))
    else:
        anchor = dom.types_node or dom.predicates_node
        if anchor is not None and anchor is dom.types_node:
            step.domain.append((anchor.end, anchor.end, f" (:constants {decl})"))
        elif anchor is not None:
            step.domain.append((anchor.start, anchor.start, f"(:constants {decl}) "))
        else:
            step.domain.append((dom.root.end - 1, dom.root.end - 1, f" (:constants {decl})"))
    step.notes.append(f"the domain uses {', '.join(undeclared)} as constants without declaring them (only the "
                      f"problem declares them, as objects); they were moved from the problem's :objects to the "
                      f"domain's (:constants {decl})")
    return step, list(undeclared)
