"""A problem's facts read from its PDDL text, and what the mapping needs from a ground truth.

:func:`facts_from_pddl` reads the objects, types, predicate signatures, initial atoms and positive
goal atoms with the planning layer's reader (:mod:`tapas_mcp.planning.pddl`: its size and depth
limits, its strict structure pass; a malformed file is a :class:`tapas_mcp.errors.PDDLError`, never
a silently different reading). No planner or UP parser runs on the text: the structural mapping
needs only these facts, so a construct it does not use (``forall`` goals, derived predicates,
numeric comparisons) is left out rather than rejected. :func:`ground_truth_info` parses a trusted
ground truth with UP for the action signatures and the facts above.
"""

from __future__ import annotations

from typing import Any

from tapas_mcp.planning.mapping.info import GroundTruthInfo, ProblemFacts
from tapas_mcp.planning.pddl.decls import Decl, conjuncts, decl_type, parse_domain, parse_problem
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES, SList, Source, clean_text, flat_atom
from tapas_mcp.planning.pddl_io import load_pddl  # UP itself is imported by load_pddl, on first use

__all__ = ["facts_from_pddl", "ground_truth_info"]

#: goal connectives under which an atom is not simply required true
_NOT_POSITIVE = frozenset({"not", "or", "imply", "exists", "forall", "preference", "=", "<", ">", "<=", ">="})


def _typed(decls: list[Decl]) -> list[tuple[str, str]]:
    """(name, type) per declaration; untyped: ``object``; ``(either a b)``: its first type."""
    return [(d.name.text, (decl_type(d) or ["object"])[0]) for d in decls]


def _atom(node: Any) -> list[str] | None:
    parts = flat_atom(node)
    return None if parts is None else [parts[0], *parts[1]]


def facts_from_pddl(domain_pddl: str, problem_pddl: str, *, max_bytes: int = DEFAULT_MAX_BYTES) -> ProblemFacts:
    """The objects, predicate signatures, initial atoms and positive goal atoms of a problem
    (names lower-cased, as PDDL compares them). Raises :class:`tapas_mcp.errors.PDDLError` when a
    file does not read."""
    dom = parse_domain(Source(clean_text(domain_pddl, "domain", max_bytes), "domain"))
    prob = parse_problem(Source(clean_text(problem_pddl, "problem", max_bytes), "problem"))
    parents: dict[str, str | None] = {"object": None}
    for name, parent in _typed(dom.types):
        parents[name] = parent if parent != name else None
        parents.setdefault(parent, None)
    objects = dict(_typed(dom.constants))
    objects.update(_typed(prob.objects))
    predicates: dict[str, list[str]] = {}
    for name, decls, _ in dom.predicates + dom.functions:
        predicates[name.text] = [t for _, t in _typed(decls)]
    init: list[list[str]] = []
    for node in prob.init:
        a = _atom(node)
        if a is not None:
            init.append(a)
        elif isinstance(node, SList) and len(node.items) == 3 and node.head() == "=" and _atom(node.items[1]):
            init.append(_atom(node.items[1]))  # a numeric fluent's initial value: its arguments matter here
    goal: list[list[str]] = []
    for sec in prob.root.items[2:]:
        if isinstance(sec, SList) and sec.head() == ":goal":
            for n in (c for node in sec.items[1:] for c in conjuncts(node)):
                a = _atom(n)
                if a is not None and a[0] not in _NOT_POSITIVE:
                    goal.append(a)
    for o, t in objects.items():
        parents.setdefault(t, "object" if t != "object" else None)
    return ProblemFacts(objects=objects, parents=parents, predicates=predicates, init=init, goal=goal)


def ground_truth_info(domain_pddl: str, problem_pddl: str) -> GroundTruthInfo:
    """Signatures, objects and types of a ground-truth domain + problem, in original names.

    Parsed in this process with our reader and normaliser (trusted benchmark files only).
    """
    parsed = load_pddl(domain_pddl, problem_pddl)
    problem, names = parsed.problem, parsed.names
    actions: dict[str, list[list[str]]] = {}
    for a in problem.actions:
        actions.setdefault(names.action(a.name), []).append([p.type.name for p in a.parameters])
    objects = {names.obj(o.name): o.type.name for o in problem.all_objects}
    parents = {t.name: (t.father.name if t.father is not None else None) for t in problem.user_types}
    return GroundTruthInfo(actions=actions, objects=objects, parents=parents,
                           facts=facts_from_pddl(domain_pddl, problem_pddl))
