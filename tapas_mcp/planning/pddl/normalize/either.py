"""Pass 4: ``(either t1 t2)`` types, which UP does not have (UP types have one parent).

In a *predicate or function* parameter it becomes the closest common supertype of t1 and t2. This is
faithful: which atoms can become true is decided by action parameters, which keep their exact types,
and the problem's init facts of that predicate are checked to use only t1/t2 objects. In an *action*
parameter the action is expanded into one copy per alternative (``name--t1``, ``name--t2``), mapped
back to ``name`` in plans; this pass also renames the types of the other actions' parameters.
"""

from __future__ import annotations

import itertools

from tapas_mcp.planning.pddl.decls import ancestors, subtype
from tapas_mcp.planning.pddl.normalize.base import Doc, Edit, Edits, Step, Tables, fresh, type_atoms
from tapas_mcp.planning.pddl.sexpr import Atom, SList


def widen_fluent_params(doc: Doc, tables: Tables, type_ren: dict[str, str]) -> Step:
    """``either`` in predicate / function parameters -> the closest common supertype; init facts of
    those predicates must use objects of one of the alternatives (else a :class:`PDDLError`)."""
    dom, prob = doc.dom, doc.prob
    step = Step()
    widened: dict[str, list[tuple[int, set[str]]]] = {}
    for a, decls, _ in (*dom.predicates, *dom.functions):
        for i, dcl in enumerate(decls):
            if isinstance(dcl.type, SList):
                alts = [x.text for x in dcl.type.items[1:]]
                chains = [ancestors(t, tables.parent) for t in alts]
                common = next(t for t in chains[0] if all(t in c for c in chains[1:]))
                step.domain.append((dcl.type.start, dcl.type.end, type_ren.get(common, common)))
                widened.setdefault(a.text, []).append((i, set(alts)))
                step.notes.append(f"{a.text}: parameter {dcl.name.text} has type (either {' '.join(alts)}); UP needs "
                                  f"one type per parameter, so it is {common!r}, their closest common supertype "
                                  f"(faithful: actions keep their exact parameter types, and init facts were checked "
                                  f"to use only {'/'.join(alts)} objects)")
    if widened and prob:
        all_types = {**tables.const_types, **tables.obj_types}
        for f in prob.init:
            if isinstance(f, SList) and f.head() in widened:
                args = f.items[1:]
                for i, alts in widened[f.head()]:
                    if i < len(args) and isinstance(args[i], Atom) and args[i].text in all_types:
                        ot = all_types[args[i].text]
                        if not any(subtype(ot, t, tables.parent) for t in alts):
                            raise doc.psrc.err(f"{args[i].text!r} has type {ot!r}, but argument {i + 1} of "
                                               f"{f.head()} must be one of {', '.join(sorted(alts))}", args[i].start)
    return step


def expand_actions(doc: Doc, type_ren: dict[str, str], used: set[str],
                   planned: list[Edit]) -> tuple[Step, dict[str, str]]:
    """Actions' parameter types renamed; an action with ``either`` parameters replaced by its copies
    (``planned``: the earlier passes' domain edits, replayed inside each copy; the copy's edit spans
    the whole action, so it wins over them, :meth:`Edits.apply`). Returns the step and the map
    internal action name -> original one."""
    dsrc, dom = doc.dsrc, doc.dom
    step = Step()
    actions: dict[str, str] = {}
    appended: list[str] = []
    for act in dom.actions:
        either_params = [d for d in act.params if isinstance(d.type, SList)]
        if not either_params:
            step.domain += [(t.start, t.end, type_ren[t.text]) for t in type_atoms(act.params) if t.text in type_ren]
            continue
        alts_lists = [[x.text for x in d.type.items[1:]] for d in either_params]
        copies = []
        inner = [e for e in planned if act.node.start <= e[0] and e[1] <= act.node.end]
        for combo in itertools.product(*alts_lists):
            sub = Edits(dsrc.text, inner)
            iname = fresh(act.name.text, "-".join(combo), used).replace(f"{act.name.text}-", f"{act.name.text}--", 1)
            used.add(iname)
            sub.replace(act.name.start, act.name.end, iname)
            for dcl, t in zip(either_params, combo):
                sub.replace(dcl.type.start, dcl.type.end, type_ren.get(t, t))
            for t in type_atoms([d for d in act.params if not isinstance(d.type, SList)]):
                if t.text in type_ren:
                    sub.replace(t.start, t.end, type_ren[t.text])
            full = sub.apply()
            shift = len(full) - len(dsrc.text)
            copies.append(full[act.node.start: act.node.end + shift])
            actions[iname] = act.name.text
        step.domain.append((act.node.start, act.node.end, copies[0]))
        appended.extend(copies[1:])
        step.notes.append(f"action {act.name.text}: (either ...) parameter types; it was expanded into "
                          f"{len(copies)} actions, one per type "
                          f"({', '.join(k for k, v in actions.items() if v == act.name.text)}),"
                          f" mapped back to {act.name.text!r} in plans")
    if appended:
        step.domain.append((dom.root.end - 1, dom.root.end - 1, "\n" + "\n".join(appended) + "\n"))
    return step, actions
