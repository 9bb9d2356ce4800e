"""The solver-debugger loop behind the ``debug`` tool (issue 4, paper §IV-A).

For a workspace with UP code: build (sandbox) -> solve (planner worker) -> validate. On a failure
(code issues, unsolvable / unsupported / error, invalid plan) the debugger agent retrieves UP
documentation passages, the LLM proposes the corrected code of one part, and the proposal is
submitted through the same checks as any other code (a new version with author ``debugger``, a
reason and a diff). Repeats up to ``max_rounds``; the workspace keeps its last good version
whenever a proposal fails the checks.
"""

from __future__ import annotations

import threading
import time
from typing import Literal

import anyio
from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.llm.usage import UsageSnapshot
from tapas_mcp.ops.authoring import current_parts, submit_stage
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning import api
from tapas_mcp.results import CodeIssue, SolveResult

__all__ = ["DebugRound", "DebugResult", "debug_workspace", "retriever_for"]

_RETRIEVERS: dict[str, object] = {}
_RETRIEVER_LOCK = threading.Lock()


class DebugRound(BaseModel):
    model_config = ConfigDict(extra="forbid")

    failure: str = Field(description="what failed before this round")
    stage: str | None = Field(default=None, description="the part the debugger changed")
    passages: list[str] = Field(default_factory=list, description="ids of the retrieved passages (cited first)")
    rationale: str = ""
    diff: str = ""
    accepted: bool = Field(default=False, description="the proposal passed the checks and is the new version")
    version: int | None = None
    issues: list[CodeIssue] = Field(default_factory=list, description="why a proposal was rejected")


class DebugResult(BaseModel):
    model_config = ConfigDict(extra="forbid")

    workspace: str
    outcome: Literal["fixed", "already_ok", "not_fixed"]
    rounds: list[DebugRound] = Field(default_factory=list)
    solve: SolveResult | None = Field(default=None, description="the last solve (after the last accepted fix)")
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    elapsed_s: float = 0.0


def retriever_for(rt: Runtime):
    """The RAG index over UP documentation (built or loaded once per data directory)."""
    key = str(rt.settings.home)
    with _RETRIEVER_LOCK:
        if key not in _RETRIEVERS:
            from tapas_mcp.rag.index import build_index

            _RETRIEVERS[key] = build_index(None, settings=rt.settings)
        return _RETRIEVERS[key]


async def _diagnose(rt: Runtime, ws: str):
    """(failure or None, last SolveResult or None)."""
    from tapas_mcp.agents.debugger import Failure

    parts = current_parts(rt, ws)
    build = await api.build_model(rt.pool, rt.settings, [parts[s] for s in api.STAGES if s in parts],
                                  max((s for s in parts), key=api.STAGES.index))
    if not build.ok:
        return Failure.from_build(build), None
    if not all(s in parts for s in api.STAGES):
        return None, None
    result = await api.solve_pddl(rt.pool, rt.settings, build.domain_pddl or "", build.problem_pddl or "")
    if result.status == "solved" and result.validation is not None and result.validation.valid:
        return None, result
    return Failure.from_solve(result), result


async def debug_workspace(rt: Runtime, workspace: str, *, max_rounds: int = 3, services=None) -> DebugResult:
    from tapas_mcp.agents.debugger import describe_failure, propose_fix
    from tapas_mcp.ops.llm_ops import services_for

    if not 1 <= max_rounds <= 10:
        raise InvalidInput(f"max_rounds must be in 1..10, got {max_rounds}")
    started = time.perf_counter()
    rt.store.get(workspace)
    if "domain" not in current_parts(rt, workspace):
        raise NotFound(f"workspace {workspace} has no UP code to debug",
                       hint="debug works on models written as UP code (generate_domain ...); for PDDL use validate_plan")
    services = services or services_for(rt)
    services.require()
    before = services.meter.snapshot()
    retriever = await anyio.to_thread.run_sync(retriever_for, rt)
    rounds: list[DebugRound] = []
    failure, result = await _diagnose(rt, workspace)
    if failure is None:
        return DebugResult(workspace=workspace, outcome="already_ok", solve=result,
                           elapsed_s=time.perf_counter() - started)
    llm = services.backend("debugger")
    for _ in range(max_rounds):
        parts = list(current_parts(rt, workspace).values())
        prop = await anyio.to_thread.run_sync(lambda: propose_fix(parts, failure, llm, retriever))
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
            from tapas_mcp.agents.debugger import Failure

            failure = Failure(issues=sub.issues)
            continue
        failure, result = await _diagnose(rt, workspace)
        if failure is None:
            break
    return DebugResult(
        workspace=workspace, outcome="fixed" if failure is None else "not_fixed", rounds=rounds, solve=result,
        llm_usage=services.meter.snapshot().since(before), elapsed_s=time.perf_counter() - started,
    )
