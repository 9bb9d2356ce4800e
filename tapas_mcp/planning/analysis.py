"""Planning-model analysis that needs no LLM (runs in-process or in the sandbox jobs ``unreachable_goals`` and
``explain_no_plan``, :mod:`tapas_mcp.planning.jobs`)."""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["relaxed_unreachable_goals", "goals_hold_initially", "InitialState", "unsolvable_hint", "timeout_hint"]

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


class InitialState:
    """A UP state over explicit initial values + fluent defaults (without grounding the problem:
    ``problem.initial_values`` enumerates every ground fluent)."""

    class Undefined(Exception):
        pass

    def __init__(self, problem: Any) -> None:
        self.explicit = problem.explicit_initial_values
        self.defaults = problem.fluents_defaults

    def get_value(self, fe: Any) -> Any:
        if fe in self.explicit:
            return self.explicit[fe]
        d = self.defaults.get(fe.fluent())
        if d is None:
            raise InitialState.Undefined(str(fe))
        return d


def goals_hold_initially(problem: Any, goals: list[Any] | None = None) -> bool | None:
    """True when every goal (default: the problem's) already holds in the initial state, so the
    empty plan solves the problem; None when there are no goals or they cannot be evaluated."""
    goals = list(problem.goals) if goals is None else list(goals)
    if not goals:
        return None
    try:
        from unified_planning.model.walkers import StateEvaluator  # UP (heavy): on first use

        state, ev = InitialState(problem), StateEvaluator(problem)
        return all(ev.evaluate(g, state).is_true() for g in goals)
    except InitialState.Undefined:
        return None
    except Exception as exc:  # noqa: BLE001 - best effort check
        log.debug("goal evaluation skipped: %r", exc)
        return None


def unsolvable_hint(unreachable: list[str] | None) -> str:
    """What to look at for an unsolvable problem, from :func:`relaxed_unreachable_goals`."""
    if unreachable:
        return ("goal atom(s) unreachable even when delete effects are ignored (no action sequence can make "
                f"them true from the initial state): {', '.join(unreachable[:20])}"
                + (f" and {len(unreachable) - 20} more" if len(unreachable) > 20 else "")
                + "; check the initial state and the effects and preconditions of the actions that should "
                  "achieve them (a missing object, fact or action effect)")
    if unreachable == []:
        return ("every goal atom is reachable when delete effects are ignored: the goals conflict with each "
                "other, or preconditions and delete effects block them (check negative preconditions and "
                "effects that undo earlier goals)")
    return ("the relaxed reachability analysis does not apply to this problem (numeric or temporal): check that "
            "the initial state, the actions' preconditions and effects and the goal fit together")


def timeout_hint(unreachable: list[str] | None, timeout_s: float) -> str:
    """What to do after a timeout, from the relaxed-reachability verdict (:func:`tapas_mcp.planning.solver.no_plan_facts`)."""
    if unreachable:
        return ("the model cannot reach its goal, so no budget helps: " + unsolvable_hint(unreachable))
    if unreachable == []:
        return (f"every goal atom is reachable when delete effects are ignored: the formulation may be too hard "
                f"for the {timeout_s:g} s budget (raise timeout_s), or it is unsolvable for a reason the relaxation "
                "cannot see: check orientation and ordering constraints (which way a direction or adjacency "
                "reads, negative preconditions, delete effects that undo an earlier goal) and actions that "
                "lead into dead ends")
    return (f"no plan within {timeout_s:g} s, and the relaxed reachability analysis does not apply to this "
            "problem or did not finish: raise timeout_s, or make the model smaller (fewer objects, fewer action "
            "parameters) and check that the initial state, the actions and the goal fit together")


def relaxed_unreachable_goals(problem: Any, *, max_actions: int = 20000) -> list[str] | None:
    """Goal atoms not reachable even when delete effects are ignored (None: cannot analyse).

    Grounds the problem with UP's grounder, then computes the delete-relaxed fixpoint from the
    initial state (negative and non-atomic preconditions are treated as satisfiable, so the
    answer is sound: a listed atom is truly unreachable). Only for problems with instantaneous
    actions and boolean fluents.
    """
    try:
        # UP (heavy): on first use; inside the try, as the analysis is best effort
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
    if len(grounded.actions) > max_actions:  # a cut-off action list could call reachable atoms unreachable
        log.debug("relaxed analysis skipped: %d ground actions", len(grounded.actions))
        return None
    actions = []
    for a in grounded.actions:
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
