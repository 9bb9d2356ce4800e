"""The solver-debugger loop behind the ``debug`` tool (issue 4, paper §IV-A).

For a workspace with UP code: build (sandbox) -> solve (planner worker) -> validate. On a failure
(code issues, unsolvable / timeout / unsupported / error, invalid plan) the debugger agent retrieves UP
documentation passages, the LLM proposes the corrected code of one part, and the proposal is
submitted through the same checks as any other code (a new version with author ``debugger``, a
reason and a diff). Repeats up to ``max_rounds``; the workspace keeps its last good version
whenever a proposal fails the checks.
"""

from __future__ import annotations

import logging
import time

import anyio

from tapas_mcp.agents.debugger import Failure, describe_failure, propose_fix
from tapas_mcp.agents.turns import AgentLLM
from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.llm import MeteredBackend, UsageMeter
from tapas_mcp.ops import planning_ops
from tapas_mcp.ops.authoring import current_parts, submit_stage
from tapas_mcp.ops.models import DebugResult, DebugRound, SolveOutcome
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning import api
from tapas_mcp.results import STAGES, CodeIssue

__all__ = ["DebugRound", "DebugResult", "debug_workspace", "solve_with_debug", "debug_failed_solve",
           "debug_for_agents", "goes_to_debugger", "AGENT_FAILURES", "AGENT_DEBUG_ROUNDS"]

log = logging.getLogger("tapas_mcp.ops.debug_ops")

async def _diagnose(rt: Runtime, ws: str, planner: str, timeout_s: float | None):
    """(failure or None, last SolveResult or None), solving with ``planner`` and ``timeout_s``."""
    parts = current_parts(rt, ws)
    build = await api.build_model(rt.pool, rt.settings, [parts[s] for s in STAGES if s in parts],
                                  max((s for s in parts), key=STAGES.index))
    if not build.ok:
        return Failure.from_build(build), None
    if not all(s in parts for s in STAGES):
        return None, None
    result = await api.solve_pddl(rt.pool, rt.settings, build.domain_pddl or "", build.problem_pddl or "",
                                  planner=planner, timeout_s=timeout_s)
    if result.status == "solved" and result.validation is not None and result.validation.valid:
        return None, result
    unreachable = _unreachable(result)
    if result.status == "unsolvable" and unreachable is None:  # facts, not just "unsolvable", for the LLM
        unreachable = await api.unreachable_goals(rt.pool, rt.settings, build.domain_pddl or "",
                                                  build.problem_pddl or "")
    return _failure(result, unreachable), result


def _unreachable(result) -> list[str] | None:
    """The unreachable goal atoms the solve already computed for an unsolvable result or a timeout
    (None: not known)."""
    details = (result.error.details or {}) if result.error is not None else {}
    found = details.get("unreachable_goals")
    return list(found) if isinstance(found, list) else None


def _failure(result, unreachable: list[str] | None = None):
    """The debugger's failure for a solve result. A timeout carries its explanation (planning.api:
    the configurations tried, the relaxed-reachability verdict, the grounded size) in its message,
    and its hint (what to revise) and unreachable goals become facts."""
    failure = Failure.from_solve(result, unreachable=unreachable)
    if result.status == "timeout":
        facts = [f"goal atom {a} is unreachable even ignoring delete effects (no action sequence can make it "
                 "true), so the model has no plan whatever the budget" for a in (unreachable or [])[:20]]
        if result.error is not None and result.error.hint:
            facts.append(result.error.hint)
        failure.facts = [*failure.facts, *facts]
    return failure


async def debug_workspace(rt: Runtime, workspace: str, *, max_rounds: int = 3, services=None,
                          planner: str = "auto", timeout_s: float | None = None, failed=None) -> DebugResult:
    """Debug rounds on ``workspace``; every diagnosis solves with ``planner`` and ``timeout_s``.
    ``failed``: the failed SolveResult of the current model, when the caller has just solved it
    (the first diagnosis then reuses it instead of solving again)."""
    if not 1 <= max_rounds <= 10:
        raise InvalidInput(f"max_rounds must be in 1..10, got {max_rounds}")
    started = time.perf_counter()
    rt.store.get(workspace)
    if "domain" not in current_parts(rt, workspace):
        raise NotFound(f"workspace {workspace} has no UP code to debug",
                       hint="debug works on models written as UP code (generate_domain ...); for PDDL use validate_plan")
    services = services or rt.llm
    services.require()
    meter = UsageMeter()  # this run's calls alone (the services' meter may be shared by parallel calls)
    retriever = await anyio.to_thread.run_sync(rt.doc_retriever)
    rounds: list[DebugRound] = []
    if failed is not None:
        failure, result = _failure(failed, _unreachable(failed)), failed
    else:
        failure, result = await _diagnose(rt, workspace, planner, timeout_s)
    if failure is None:
        return DebugResult(workspace=workspace, outcome="already_ok", solve=result,
                           elapsed_s=time.perf_counter() - started)
    llm = AgentLLM(MeteredBackend(services.backend("debugger"), meter, agent="debugger"), "debugger", workspace)
    for _ in range(max_rounds):
        parts = list(current_parts(rt, workspace).values())
        prop = await propose_fix(parts, failure, llm, retriever)
        rnd = DebugRound(failure=describe_failure(failure)[:2000], stage=prop.stage,
                         passages=[p.id for p in sorted(prop.passages, key=lambda p: not p.cited)],
                         rationale=prop.rationale, diff=prop.diff)
        rounds.append(rnd)
        if not prop.ok or not prop.stage or prop.code is None:
            rnd.issues = [CodeIssue(part="combined", kind="output",
                                    message=(prop.error.message if prop.error else "no usable fix proposed"))]
            break
        sub = await submit_stage(rt, prop.stage, prop.code, workspace=workspace, author="debugger",
                                 reason=f"debugger: {prop.rationale[:300]}")
        rnd.accepted, rnd.version, rnd.issues = sub.accepted, sub.version, sub.issues
        if not sub.accepted:
            failure = Failure(issues=sub.issues)
            continue
        failure, result = await _diagnose(rt, workspace, planner, timeout_s)
        if failure is None:
            break
    return DebugResult(
        workspace=workspace, outcome="fixed" if failure is None else "not_fixed", rounds=rounds, solve=result,
        llm_usage=meter.snapshot(), elapsed_s=time.perf_counter() - started,
    )


#: planner outcomes that point at a modelling error (the ``solve`` tool's debug option; a timeout
#: there is the caller's budget to raise)
_MODEL_FAILURES = {"unsolvable", "unsupported", "error"}
#: what the agents (plan_task, the LLM+P bench) send to the solver-debugger: the model has no plan,
#: or none was found in the budget (a formulation too hard, or unsolvable in a way no configuration
#: proved: the timeout's explanation says which is likely), so a revised formulation may help
AGENT_FAILURES = frozenset({"unsolvable", "timeout"})
#: solver-debugger rounds for the agents (each round solves again, up to timeout_s)
AGENT_DEBUG_ROUNDS = 2


def goes_to_debugger(out: SolveOutcome) -> bool:
    """The agents' solve ``out`` goes to the solver-debugger: a UP-code model with no plan
    (:data:`AGENT_FAILURES`)."""
    return out.result.status in AGENT_FAILURES and out.source == "code"


async def debug_for_agents(rt: Runtime, workspace: str, out: SolveOutcome, *, services,
                           timeout_s: float | None) -> tuple[SolveOutcome, str | None]:
    """plan_task's and the bench's route: a UP-code model whose solve ``out`` has no plan
    (:data:`AGENT_FAILURES`) goes to :func:`debug_failed_solve`. Returns (the outcome, None), or
    (``out`` unchanged, the reason) when the debugger cannot run (e.g. no documentation index): the
    failed solve is never lost."""
    if not goes_to_debugger(out):
        return out, None
    try:
        return await debug_failed_solve(rt, workspace, out, services=services, timeout_s=timeout_s,
                                        max_rounds=AGENT_DEBUG_ROUNDS), None
    except Exception as exc:  # noqa: BLE001 - the solve result stands; the reason is reported
        log.warning("solver-debugger on %s failed: %s: %s", workspace, type(exc).__name__, exc)
        return out, f"{getattr(exc, 'message', None) or exc}"[:300]


async def debug_failed_solve(rt: Runtime, workspace: str, out: SolveOutcome, *, services=None,
                             planner: str = "auto", timeout_s: float | None = None,
                             max_rounds: int = 3) -> SolveOutcome:
    """Run the solver-debugger on the workspace whose solve ``out`` failed (its result is the first
    diagnosis); the outcome has the debugger's rounds in ``debug`` and, when fixed, the repaired
    solve (recorded as the workspace's plan, with the versions it was computed from)."""
    dbg = await debug_workspace(rt, workspace, services=services, failed=out.result, planner=planner,
                                timeout_s=timeout_s, max_rounds=max_rounds)
    if dbg.outcome == "fixed" and dbg.solve is not None:
        versions = rt.store.current_versions(workspace)
        src = {s: versions[s] for s in STAGES}
        plan_id = rt.store.record_plan(workspace, dbg.solve.model_dump(mode="json"), src, origin="code")
        return out.model_copy(update={"result": dbg.solve, "source_versions": src, "plan_id": plan_id, "debug": dbg})
    return out.model_copy(update={"debug": dbg})


async def solve_with_debug(rt: Runtime, *, workspace: str | None, services=None, **solve_args) -> SolveOutcome:
    """``planning_ops.solve``; for a UP-code workspace whose model fails to build, is unsolvable /
    unsupported / errors, or yields an invalid plan, run the solver-debugger (when an LLM is
    configured) and return the repaired solve with the debugger's rounds in ``debug``."""
    services = services or rt.llm
    can_debug = (workspace is not None and solve_args.get("domain_pddl") is None and services.configured
                 and "domain" in current_parts(rt, workspace))
    limits = {"planner": solve_args.get("planner", "auto"), "timeout_s": solve_args.get("timeout_s")}
    try:
        out = await planning_ops.solve(rt, workspace=workspace, **solve_args)
    except InvalidInput:
        if not can_debug:
            raise
        dbg = await debug_workspace(rt, workspace, services=services, **limits)
        if dbg.solve is None:
            raise
        versions = rt.store.current_versions(workspace)
        src = {s: versions[s] for s in STAGES if s in versions}
        plan_id = rt.store.record_plan(workspace, dbg.solve.model_dump(mode="json"), src, origin="code")
        return SolveOutcome(workspace=workspace, source="code", source_versions=src, result=dbg.solve,
                            plan_id=plan_id, debug=dbg)
    res = out.result
    failed = res.status in _MODEL_FAILURES or (res.status == "solved" and res.validation is not None
                                               and res.validation.valid is False)
    if not (can_debug and out.source == "code" and failed):
        return out
    return await debug_failed_solve(rt, workspace, out, services=services, **limits)
