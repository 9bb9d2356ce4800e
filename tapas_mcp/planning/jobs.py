"""Registry of sandboxed job handlers: ``JOBS[kind](payload: dict) -> dict`` (JSON in, JSON out).

Handlers run **inside a forked, hardened child** (see :mod:`tapas_mcp.planning.sandbox`), never in
the server process. The registry is only reachable through :class:`SandboxPool.run`; the MCP server
calls pool methods with fixed kinds and never lets a client choose ``kind``.

Adding a job: import the implementing module *lazily* inside the handler (the zygote imports this
registry before it configures UP, which the implementing modules import), and list the module in
:data:`PRELOAD` so the zygote imports it before forking (after hardening, a child can no longer read
most files, so late imports of new modules may fail)::

    def _build_model(payload):
        from tapas_mcp.planning.model import job_build_model
        return job_build_model(payload)
    JOBS["build_model"] = _build_model
    PRELOAD.append("tapas_mcp.planning.model")

Test-only kinds (e.g. ``exec_unchecked``) live in :mod:`tapas_mcp.planning.sandbox.testjobs` and
are loaded only by pools created with ``test_jobs=True``.
"""

from __future__ import annotations

import os
import time
from typing import Callable

__all__ = ["JOBS", "PRELOAD", "WARM_UP"]


def _ping(payload: dict) -> dict:
    """Liveness check: echoes ``payload['echo']`` and reports the child's identity."""
    return {"pong": True, "echo": payload.get("echo"), "pid": os.getpid(), "uid": os.getuid(), "time": time.time()}


def _up_selftest(payload: dict) -> dict:
    """Build a tiny UP problem in the child (proves UP works after hardening)."""
    from unified_planning.shortcuts import BoolType, Fluent, InstantaneousAction, Not, Object, Problem, UserType

    block = UserType("Block")
    clear = Fluent("clear", BoolType(), b=block)
    pick = InstantaneousAction("pick", b=block)
    pick.add_precondition(clear(pick.parameter("b")))
    pick.add_effect(clear(pick.parameter("b")), False)
    problem = Problem(payload.get("name", "selftest"))
    problem.add_fluent(clear, default_initial_value=False)
    problem.add_action(pick)
    a = Object("a", block)
    problem.add_object(a)
    problem.set_initial_value(clear(a), True)
    problem.add_goal(Not(clear(a)))
    return {"name": problem.name, "fluents": len(problem.fluents), "actions": len(problem.actions),
            "objects": len(problem.all_objects), "kind": sorted(problem.kind.features)}


def _build_model(payload: dict) -> dict:
    """``{"parts": [CodePart json], "stage": Stage}`` -> ``ModelBuild`` json (tapas_mcp.planning.model)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.model import job_build_model

    return job_build_model(payload)


def _parse_pddl(payload: dict) -> dict:
    """``{"domain", "problem"?, "max_bytes"?}`` -> ``{"summary": ModelSummary json, "domain", "problem", "notes",
    "names"}`` (the normalised texts, their notes and name map: tapas_mcp.planning.pddl_io) or
    ``{"error": ErrorInfo json}``."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.errors import PDDLError
    from tapas_mcp.planning.analysis import goals_hold_initially
    from tapas_mcp.planning.model.summary import summarize
    from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES
    from tapas_mcp.planning.pddl_io import load_pddl

    try:
        parsed = load_pddl(payload["domain"], payload.get("problem"),
                           max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
    except PDDLError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    norm = parsed.normalized
    notes = list(norm.notes)
    if payload.get("problem") is not None and goals_hold_initially(parsed.problem):
        notes.append("the goal already holds in the initial state, so the empty plan solves the problem "
                     "(check that the goal describes the desired final state, not the current one)")
    return {"summary": summarize(parsed.problem).model_dump(mode="json"), "domain": norm.domain,
            "problem": norm.problem, "notes": notes, "names": norm.names.to_dict()}


def _solve(payload: dict) -> dict:
    """``{"domain", "problem", "planner", "timeout_s"}`` -> ``SolveResult`` json (tapas_mcp.planning.solver)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.solver import job_solve

    return job_solve(payload)


def _validate(payload: dict) -> dict:
    """``{"domain", "problem", "plan"}`` -> ``ValidationResult`` json (tapas_mcp.planning.validate)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.validate import job_validate

    return job_validate(payload)


def _unreachable_goals(payload: dict) -> dict:
    """``{"domain", "problem"}`` -> ``{"unreachable": [goal atoms] | None}`` (tapas_mcp.planning.analysis)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.analysis import relaxed_unreachable_goals
    from tapas_mcp.planning.pddl_io import load_pddl

    return {"unreachable": relaxed_unreachable_goals(load_pddl(payload["domain"], payload["problem"]).problem)}


def _explain_no_plan(payload: dict) -> dict:
    """``{"domain", "problem"}`` -> relaxed reachability and grounding size (solver.no_plan_facts)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.pddl_io import load_pddl
    from tapas_mcp.planning.solver import no_plan_facts

    parsed = load_pddl(payload["domain"], payload["problem"])
    return no_plan_facts(parsed.problem, parsed.names)


def _simulate(payload: dict) -> dict:
    """``{"domain", "problem", "plan"}`` -> ``{"initial", "facts", "steps", "applied", "step_error", "truncated"}``
    (tapas_mcp.planning.simulate)."""
    # lazy: a job's module (UP) loads in the sandbox child when the job first runs, not when the registry is read
    from tapas_mcp.planning.simulate import job_simulate

    return job_simulate(payload)


JOBS: dict[str, Callable[[dict], dict]] = {
    "ping": _ping,
    "up_selftest": _up_selftest,
    "build_model": _build_model,
    "parse_pddl": _parse_pddl,
    "solve": _solve,
    "validate": _validate,
    "unreachable_goals": _unreachable_goals,
    "explain_no_plan": _explain_no_plan,
    "simulate": _simulate,
}

#: modules the zygote imports before forking (handlers' implementation modules)
PRELOAD: list[str] = ["tapas_mcp.planning.model"]
# parse_pddl / solve / validate (helper B): our modules and the UP parts they import lazily
PRELOAD += ["tapas_mcp.planning.pddl_io", "tapas_mcp.planning.solver", "tapas_mcp.planning.validate",
            "tapas_mcp.planning._up", "pyparsing", "unified_planning.io", "unified_planning.engines.plan_validator",
            "unified_planning.engines.sequential_simulator", "unified_planning.model.walkers"]
# unreachable_goals, explain_no_plan: the delete-relaxed reachability analysis and UP's grounder
PRELOAD += ["tapas_mcp.planning.analysis", "unified_planning.engines.compilers.grounder"]
# simulate: the trajectory and final state of a plan (the plan-intent check)
PRELOAD += ["tapas_mcp.planning.simulate"]

#: functions the zygote runs once after the imports, before forking (they fill the caches a job would
#: otherwise fill again in every child: see ``solver.warm_up``)
WARM_UP: list[str] = ["tapas_mcp.planning.solver:warm_up"]
