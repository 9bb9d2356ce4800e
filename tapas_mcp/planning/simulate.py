"""What a plan does: the plan replayed on UP's sequential simulator (sandbox job ``simulate``).

Used by the plan-intent check: the facts that hold initially and at the end, and what each step
added and deleted (the trajectory), come from the model, not from an LLM.
"""

from __future__ import annotations

import itertools
from typing import Any

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning._up import silence
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.validate import _StepError, to_up_plan
from tapas_mcp.results import PlanStep

__all__ = ["simulate", "job_simulate", "MAX_FACTS", "MAX_STEP_FACTS", "MAX_TRAJECTORY_STEPS"]

MAX_FACTS = 2000
#: facts listed as added (and as deleted) per step, and steps with their changes
MAX_STEP_FACTS = 50
MAX_TRAJECTORY_STEPS = 1000


def simulate(problem: Any, steps: list[PlanStep], names: NameMap = NO_NAMES) -> dict:
    """``{"initial": [facts], "facts": [facts at the end], "steps": [{"index", "action", "args", "added",
    "deleted"}], "applied": n, "step_error": str|None, "truncated": bool}`` after applying ``steps``
    (original PDDL names; ``names``: the reader's map back, ``load_pddl(...).names``) from the initial state. A fact is a true Boolean atom ``f(a, b)`` or a numeric
    value ``f(a) = v``; a step's ``added``/``deleted`` are the facts true after/before it and not
    before/after it (a numeric change is the new value added and the old one deleted). ``truncated``:
    a list was cut (``MAX_FACTS`` facts, ``MAX_STEP_FACTS`` per step, ``MAX_TRAJECTORY_STEPS`` steps)."""
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator  # heavy (UP): on first use

    silence(problem.environment)
    empty = {"initial": [], "facts": [], "steps": [], "applied": 0, "truncated": False}
    try:
        up_plan = to_up_plan(problem, steps, names)
    except _StepError as exc:
        return {**empty, "step_error": exc.reason}
    em = problem.environment.expression_manager
    grounded: dict[str, list[tuple[Any, str]]] = {}

    def atoms(f: Any) -> list[tuple[Any, str]]:  # (expression, display name) of every grounding of ``f``
        if f.name not in grounded:
            domains = [problem.objects(p.type) for p in f.signature]
            grounded[f.name] = [
                (em.FluentExp(f, [em.ObjectExp(o) for o in objs]),
                 names.display(f"{f.name}({', '.join(o.name for o in objs)})" if objs else f.name))
                for objs in itertools.product(*domains)]
        return grounded[f.name]

    cut = {"any": False}

    def facts(state: Any, fluents: Any, limit: int = MAX_FACTS) -> list[str]:
        out: list[str] = []
        for f in fluents:
            for exp, text in atoms(f):
                value = state.get_value(exp)
                if value.is_bool_constant():
                    if not value.bool_constant_value():
                        continue
                else:
                    text = f"{text} = {value}"
                if len(out) >= limit:
                    cut["any"] = True
                    return out
                out.append(text)
        return out

    def touched(action: Any) -> list[Any]:  # the fluents an action's effects may change
        found = {e.fluent.fluent().name: e.fluent.fluent() for e in action.effects}
        return [f for f in problem.fluents if f.name in found]

    sim = UPSequentialSimulator(problem, error_on_failed_checks=False)
    state = sim.get_initial_state()
    initial = facts(state, problem.fluents)
    trajectory: list[dict] = []
    applied, step_error = 0, None
    for step, ai in zip(steps, up_plan.actions):
        nxt = sim.apply(state, ai)
        if nxt is None:
            step_error = f"step {applied} is not applicable"
            break
        if applied < MAX_TRAJECTORY_STEPS:
            fl = touched(ai.action)
            before, after = facts(state, fl), facts(nxt, fl)
            was, now = set(before), set(after)
            added, deleted = [x for x in after if x not in was], [x for x in before if x not in now]
            if len(added) > MAX_STEP_FACTS or len(deleted) > MAX_STEP_FACTS:
                cut["any"] = True
            trajectory.append({"index": step.index, "action": step.action, "args": list(step.args),
                               "added": added[:MAX_STEP_FACTS], "deleted": deleted[:MAX_STEP_FACTS]})
        else:
            cut["any"] = True
        state, applied = nxt, applied + 1
    final = facts(state, problem.fluents)
    return {"initial": initial, "facts": final, "steps": trajectory, "applied": applied, "step_error": step_error,
            "truncated": cut["any"]}


def job_simulate(payload: dict) -> dict:
    """Sandbox job ``simulate``: ``{"domain", "problem", "plan": [PlanStep json]}`` -> :func:`simulate`."""
    try:
        parsed = load_pddl(payload["domain"], payload["problem"],
                           max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
    except PDDLError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    steps = [PlanStep.model_validate(s) for s in payload.get("plan") or []]
    return simulate(parsed.problem, steps, parsed.names)
