"""Planning-model analysis that needs no LLM (runs in-process or as the sandbox job ``unreachable_goals``)."""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["relaxed_unreachable_goals", "job_unreachable_goals"]

log = logging.getLogger("tapas_mcp.planning.analysis")


def _atoms_of_conjunction(expr: Any) -> tuple[list[Any], bool]:
    """Positive fluent atoms of a conjunction; ``complete`` is False if anything else was ignored."""
    out, complete = [], True
    stack = [expr]
    while stack:
        e = stack.pop()
        if e.is_and():
            stack.extend(e.args)
        elif e.is_fluent_exp():
            out.append(e)
        elif e.is_bool_constant():
            if not e.bool_constant_value():
                complete = False
        else:
            complete = False  # negations, disjunctions, comparisons: over-approximated as true
    return out, complete


def relaxed_unreachable_goals(problem: Any, *, max_actions: int = 20000) -> list[str] | None:
    """Goal atoms not reachable even when delete effects are ignored (None: cannot analyse).

    Grounds the problem with UP's grounder, then computes the delete-relaxed fixpoint from the
    initial state (negative and non-atomic preconditions are treated as satisfiable, so the
    answer is sound: a listed atom is truly unreachable). Only for problems with instantaneous
    actions and boolean fluents.
    """
    try:
        from unified_planning.engines import CompilationKind
        from unified_planning.shortcuts import Compiler, get_environment

        env = problem.environment if hasattr(problem, "environment") else get_environment()
        env.credits_stream = None
        kind = problem.kind
        if kind.has_continuous_time() or kind.has_discrete_time() or kind.has_int_fluents() or kind.has_real_fluents():
            return None
        with Compiler(problem_kind=kind, compilation_kind=CompilationKind.GROUNDING) as grounder:
            grounded = grounder.compile(problem, CompilationKind.GROUNDING).problem
    except Exception as exc:  # noqa: BLE001 - analysis is best effort
        log.debug("relaxed analysis unavailable: %s", exc)
        return None
    facts = {str(k) for k, v in grounded.initial_values.items() if v.is_bool_constant() and v.bool_constant_value()}
    actions = []
    for a in grounded.actions[:max_actions]:
        if not hasattr(a, "preconditions"):
            return None
        pre: list[str] = []
        for p in a.preconditions:
            atoms, _ = _atoms_of_conjunction(p)
            pre.extend(str(x) for x in atoms)
        adds = [str(e.fluent) for e in a.effects if e.value.is_bool_constant() and e.value.bool_constant_value()]
        actions.append((pre, adds))
    changed = True
    while changed:
        changed = False
        for pre, adds in actions:
            if all(p in facts for p in pre):
                new = [x for x in adds if x not in facts]
                if new:
                    facts.update(new)
                    changed = True
    missing: list[str] = []
    for g in grounded.goals:
        atoms, _ = _atoms_of_conjunction(g)
        missing.extend(str(x) for x in atoms if str(x) not in facts)
    return sorted(set(missing))


def job_unreachable_goals(payload: dict) -> dict:
    """Sandbox job: ``{"domain", "problem"}`` PDDL -> ``{"unreachable": [atoms] | None}``."""
    from tapas_mcp.planning.pddl_io import load_pddl

    parsed = load_pddl(payload["domain"], payload["problem"])
    return {"unreachable": relaxed_unreachable_goals(parsed.problem)}
