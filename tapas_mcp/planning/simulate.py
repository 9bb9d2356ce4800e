"""The state a plan leaves behind: the plan replayed on UP's sequential simulator (sandbox job).

Used by the plan-intent check: the facts that hold at the end come from the model, not from an LLM.
"""

from __future__ import annotations

import itertools
from typing import Any

from tapas_mcp.errors import PDDLError
from tapas_mcp.results import PlanStep

__all__ = ["final_state", "job_simulate", "MAX_FACTS"]

MAX_FACTS = 2000


def final_state(problem: Any, steps: list[PlanStep]) -> dict:
    """``{"facts": [true Boolean atoms and 'f(x) = v' numeric values], "applied": n, "step_error": str|None,
    "truncated": bool}`` after applying ``steps`` (original PDDL names) from the initial state."""
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator

    from tapas_mcp.planning._up import silence
    from tapas_mcp.planning.pddl_io import names_of
    from tapas_mcp.planning.validate import _StepError, to_up_plan

    silence(problem.environment)
    names = names_of(problem)
    try:
        up_plan = to_up_plan(problem, steps)
    except _StepError as exc:
        return {"facts": [], "applied": 0, "step_error": exc.reason, "truncated": False}
    sim = UPSequentialSimulator(problem, error_on_failed_checks=False)
    state = sim.get_initial_state()
    applied, step_error = 0, None
    for ai in up_plan.actions:
        nxt = sim.apply(state, ai)
        if nxt is None:
            step_error = f"step {applied} is not applicable"
            break
        state, applied = nxt, applied + 1
    em = problem.environment.expression_manager
    facts: list[str] = []
    truncated = False
    for f in problem.fluents:
        domains = [problem.objects(p.type) for p in f.signature]
        for objs in itertools.product(*domains):
            value = state.get_value(em.FluentExp(f, [em.ObjectExp(o) for o in objs]))
            if value.is_bool_constant():
                if not value.bool_constant_value():
                    continue
                text = names.display(f"{f.name}({', '.join(o.name for o in objs)})" if objs else f.name)
            else:
                text = names.display(f"{f.name}({', '.join(o.name for o in objs)})" if objs else f.name) + f" = {value}"
            facts.append(text)
            if len(facts) >= MAX_FACTS:
                truncated = True
                break
        if truncated:
            break
    return {"facts": facts, "applied": applied, "step_error": step_error, "truncated": truncated}


def job_simulate(payload: dict) -> dict:
    """Sandbox job ``simulate``: ``{"domain", "problem", "plan": [PlanStep json]}`` -> :func:`final_state`."""
    from tapas_mcp.planning.pddl_io import DEFAULT_MAX_BYTES, parse_pddl

    try:
        problem = parse_pddl(payload["domain"], payload["problem"],
                             max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
    except PDDLError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    steps = [PlanStep.model_validate(s) for s in payload.get("plan") or []]
    return final_state(problem, steps)
