"""LLM mode's entry points: the TAPAS agents behind generate_* (with `description`), the adaptation
tools, ``plan_task`` and the plan-intent check alone. Plain async functions (no MCP); the server
layer adds progress and the ways of asking the user.

Backends: the runtime's :class:`~tapas_mcp.ops.runtime.LLMServices` (``rt.llm``), or the
``services`` given to a call (a benchmark comparing models). The agents reach the workspace through
:class:`~tapas_mcp.ops.llm.port.OpsWorkspace`.

Questions: when an agent must ask and the user cannot be asked now, the call ends with
``needs_input`` (see :mod:`tapas_mcp.ops.llm.call`). A later call with ``answers`` (optionally
naming the token) continues the same conversations: the answers become the result of the pending
``ask_user`` call, completed generations are not repeated, and a pending change request is applied
or rejected.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import ValidationError

from tapas_mcp.agents.intent import IntentCheck
from tapas_mcp.agents.models import ADAPTATION_REQUESTS, AdaptationRecord, Question, StageOutcome
from tapas_mcp.agents.session import ElicitFn, ProgressFn
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.llm import UsageSnapshot
from tapas_mcp.ops.llm.call import Call, guarded
from tapas_mcp.ops.llm.port import open_workspace
from tapas_mcp.ops.llm.results import (
    MAX_DIFF_CHARS,
    MAX_PLAN_STEPS,
    AdaptationResult,
    LLMAuthoringResult,
    PlanTaskResult,
    trim_outcomes,
    workspace_resources,
)
from tapas_mcp.ops.models import NextCall
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.ops.workspace_ops import discard_unused
from tapas_mcp.results import STAGES, ModelSummary, Stage

__all__ = ["generate_stage", "request_change", "plan_task", "check_plan_intent", "IntentRun"]


async def generate_stage(rt: Runtime, stage: str, description: str | None, *, workspace: str | None = None,
                         answers: Mapping[str, Any] | None = None, resume: str | None = None,
                         progress: ProgressFn | None = None, elicit: ElicitFn | None = None,
                         services: LLMServices | None = None, sampling_bridge: Any = None,
                         domain_ref: str | None = None) -> LLMAuthoringResult:
    """LLM mode of generate_domain / generate_initial_state / generate_goal (``domain_ref``: a new
    workspace started from that shared domain).

    With ``answers`` for a workspace that has pending questions, the suspended work continues (see
    the module docstring). Otherwise the stage's generator writes the stage from ``description``
    (or from its stored description and current code).
    """
    if stage not in STAGES:
        raise InvalidInput(f"unknown stage {stage!r}", hint="one of: domain, initial_state, goal")
    st = Stage(stage)
    (services or rt.llm).require()
    started = time.perf_counter()
    info, created, shared = open_workspace(rt, workspace, domain_ref, stage)
    call = Call(rt, info.id, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    if shared is not None and shared.description:
        call.memory.descriptions.setdefault("domain", shared.description)

    def result(**kw: Any) -> LLMAuthoringResult:
        return _authoring(call, st, created, started, **kw)

    async def body() -> LLMAuthoringResult:
        pending, still = call.resume(answers, resume)
        if still:
            return result(status="needs_input", questions=still,
                          next_step="answer the remaining questions (call again with `answers`)")
        if pending is not None:
            await call.run(pending.steps, pending.origin, pending)
        else:
            versions = rt.store.current_versions(call.ws)
            missing = [s for s in st.upstream if s.value not in versions]
            if missing:
                return result(status="not_run", nxt=NextCall(call="create_first", stage=missing[0]))
            if description:
                call.memory.descriptions[stage] = description
            elif stage not in call.memory.descriptions and stage not in versions:
                raise InvalidInput(f"no description for the {stage}", hint="pass `description` (natural language)")
            await call.run([{"stage": stage}], f"generate_{stage}")
        if call.pending is not None:
            return result(status="needs_input", questions=call.pending.questions,
                          nxt=NextCall(call="answer", stage=st))
        return result(status="invalid" if call.failed else None, issues=call.failed.issues if call.failed else [])

    res = await _provisional(call, created, body)
    if created and not res.accepted and discard_unused(rt, call.ws, pending=res.status == "needs_input"):
        return res.model_copy(update={"workspace": None, "created_workspace": False, "resources": []})
    return res


async def _provisional(call: Call, created: bool, body):
    """``guarded(call, body)``; when it raises and this call created the workspace with nothing
    accepted into it, the workspace is removed and the error no longer names it."""
    try:
        return await guarded(call, body)
    except BaseException as exc:
        if created and discard_unused(call.rt, call.ws, pending=call.pending is not None) \
                and isinstance(exc, TapasError):
            exc.details = {k: v for k, v in (exc.details or {}).items() if k not in ("workspace", "versions")}
            exc.details["created_workspace"] = False
        raise


def _authoring(call: Call, stage: Stage, created: bool, started: float, *, status: str | None = None,
               questions: list[Question] | None = None, next_step: str | None = None, nxt: NextCall | None = None,
               issues=None) -> LLMAuthoringResult:
    """The result of generate_<stage>; its next step is ``next_step`` (a text naming no tool) or
    ``nxt`` (the server names the tool), by default the one after ``stage``."""
    s = call.session
    rt, ws = call.rt, call.ws
    mine = [o for o in s.outcomes if o.stage == stage.value]
    last = mine[-1] if mine else None
    versions = rt.store.current_versions(ws)
    if status is None:
        status = last.status if last else "not_run"
    summary = None
    latest = rt.store.latest_build(ws)
    if latest is not None and latest.ok and status not in ("needs_input", "not_run") and latest.build.get("summary"):
        summary = ModelSummary.model_validate(latest.build["summary"])
    if next_step is None and nxt is None:
        if status == "invalid":
            next_step = f"fix the description or pass code: the {stage.value} did not pass the checks"
        else:
            nxt = NextCall(call="write", stage=stage)
    accepted = status in ("accepted", "accepted_below_threshold", "unchanged")
    return LLMAuthoringResult(
        workspace=ws, created_workspace=created, stage=stage.value, accepted=accepted, version=versions.get(stage.value),
        unchanged=status == "unchanged", diff=(last.diff[:MAX_DIFF_CHARS] if last and last.diff else None),
        issues=list(issues or []), summary=summary, next_step=next_step, status=status,
        questions=list(questions or []),
        stages=trim_outcomes(s.outcomes), adaptations=s.adaptations, notes=s.notes,
        shared_domain=s.workspace.shared, llm_usage=call.usage, resources=workspace_resources(ws),
        elapsed_s=time.perf_counter() - started,
    ).resuming(call.pending.token if call.pending else None).pointing(nxt)


async def request_change(rt: Runtime, tool: str, workspace: str, arguments: Mapping[str, str], *,
                         answers: Mapping[str, Any] | None = None, resume: str | None = None,
                         progress: ProgressFn | None = None, elicit: ElicitFn | None = None,
                         services: LLMServices | None = None, sampling_bridge: Any = None) -> AdaptationResult:
    """The outer client's change request: the upstream agent applies or rejects it, and the later
    stages that exist are regenerated against the new version (same semantics as the agents' tools).
    When an agent must ask first, the request is stored with its conversation and applied (or
    rejected) by the call that brings the answers (this one with ``resume``, or any LLM-mode call
    with ``answers``)."""
    if tool not in ADAPTATION_REQUESTS:
        raise InvalidInput(f"unknown adaptation tool {tool!r}", hint=f"one of {', '.join(ADAPTATION_REQUESTS)}")
    model, target = ADAPTATION_REQUESTS[tool]
    try:
        args = model.model_validate(dict(arguments)).model_dump()
    except ValidationError as exc:
        raise InvalidInput(f"{tool} needs {', '.join(sorted({str(e['loc'][0]) for e in exc.errors() if e['loc']}))}"
                           ) from None
    (services or rt.llm).require()
    rt.store.get(workspace)
    call = Call(rt, workspace, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    s = call.session

    async def body() -> None:
        pending, still = call.resume(answers, resume) if resume else (None, [])
        if pending is not None:
            await call.run(pending.steps, pending.origin, pending)
            return
        if still:
            return
        if s.code(target) is None:
            raise InvalidInput(f"workspace {workspace} has no {target.value} to change",
                               hint=f"create it first with generate_{target.value}")
        await call.run([{"request": tool, "arguments": args}], tool)

    await guarded(call, body)
    rec = next((a for a in s.adaptations if a.requester == "client"), None)
    questions = [q for q in call.pending.questions if q.id not in call.memory.facts] if call.pending else []
    if call.pending is not None:
        decision = "needs_input"
        nxt = NextCall(call="answer_adapt", stage=call.pending.stage, agent=None if rec is not None else target.agent)
    else:
        decision = rec.decision if rec else "failed"
        nxt = NextCall(call="solve") if decision == "applied" else None
    return AdaptationResult(
        workspace=workspace, tool=tool, target=target.value, decision=decision, reason=rec.reason if rec else "",
        version=rt.store.current_versions(workspace).get(target.value),
        diff=(rec.diff[:MAX_DIFF_CHARS] if rec and rec.diff else None), stages=trim_outcomes(s.outcomes),
        adaptations=s.adaptations, questions=questions,
        notes=s.notes, shared_domain=s.workspace.shared, llm_usage=call.usage,
        resources=workspace_resources(workspace),
    ).resuming(call.pending.token if call.pending else None).pointing(nxt)


async def plan_task(rt: Runtime, domain_description: str | None, initial_state_description: str | None,
                    goal_description: str | None, *, workspace: str | None = None,
                    answers: Mapping[str, Any] | None = None, resume: str | None = None,
                    progress: ProgressFn | None = None, elicit: ElicitFn | None = None,
                    services: LLMServices | None = None, sampling_bridge: Any = None,
                    domain_ref: str | None = None) -> PlanTaskResult:
    """Domain, initial state and goal from natural language, then solve and validate, in one call.

    A follow-up call with ``answers`` (and the workspace) continues after questions to the user.
    With ``domain_ref`` the new workspace starts from that shared domain: its domain is not
    generated (``domain_description``, optional then, defaults to the shared domain's).
    """
    (services or rt.llm).require()
    started = time.perf_counter()
    info, created, shared = open_workspace(rt, workspace, domain_ref)
    call = Call(rt, info.id, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    mem = call.memory
    if shared is not None:
        mem.descriptions["domain"] = (domain_description or shared.description
                                      or f"the shared domain {shared.name} (version {shared.version})")

    async def body() -> PlanTaskResult:
        pending, still = call.resume(answers, resume)
        if still:
            return _plan_result(call, created, started, "needs_input", questions=still)
        if pending is not None:
            steps = list(pending.steps)
            if not any("solve" in st for st in steps):
                steps.append({"solve": True})
            await call.run(steps, pending.origin, pending)
        else:
            given = {"domain": domain_description, "initial_state": initial_state_description,
                     "goal": goal_description}
            for st, d in given.items():
                if d:
                    mem.descriptions[st] = d
            lacking = [st for st in STAGES if st not in mem.descriptions]
            if lacking:
                raise InvalidInput(f"plan_task needs a description of the {lacking[0]}",
                                   hint="pass domain_description, initial_state_description and goal_description")
            stages = [st for st in Stage if not (shared is not None and st == Stage.DOMAIN)]
            await call.run([*({"stage": st.value} for st in stages), {"solve": True}], "plan_task")
        if call.pending is not None:
            return _plan_result(call, created, started, "needs_input", questions=call.pending.questions)
        if call.failed is not None or call.solved is None:
            return _plan_result(call, created, started, "invalid")
        return _plan_result(call, created, started, call.solved.result.status)

    res = await _provisional(call, created, body)
    if created and discard_unused(rt, call.ws, pending=res.status == "needs_input"):
        return res.model_copy(update={"workspace": None, "created_workspace": False, "versions": {},
                                      "resources": []})
    return res


def _plan_result(call: Call, created: bool, started: float, status: str, *,
                 questions: list[Question] | None = None) -> PlanTaskResult:
    s = call.session
    solved = call.solved if status not in ("needs_input", "invalid") else None
    result = solved.result if solved else None
    truncated = False
    if result is not None and len(result.plan) > MAX_PLAN_STEPS:
        result = result.model_copy(update={"plan": result.plan[:MAX_PLAN_STEPS]})
        truncated = True
    next_step = {
        "needs_input": None,  # NextCall answer_plan: the server names the tool
        "invalid": "a stage did not pass the checks: see `stages`; refine the descriptions or pass code",
        "solved": None,
    }.get(status, "see the solve result; inspect the model via the resources")
    out = PlanTaskResult(
        workspace=call.ws, created_workspace=created, status=status, versions=call.rt.store.current_versions(call.ws),
        stages=trim_outcomes(s.outcomes), adaptations=s.adaptations, questions=list(questions or []),
        resume=call.pending.token if call.pending else None, solve=result, intent_check=call.intent, debug=call.debug,
        plan_truncated=truncated, plan_id=solved.plan_id if solved else None, notes=s.notes, next_step=next_step,
        shared_domain=s.workspace.shared, llm_usage=call.usage, resources=workspace_resources(call.ws), elapsed_s=time.perf_counter() - started,
    )
    out._intent_usage = call.check_usage
    return out.pointing(NextCall(call="answer_plan") if status == "needs_input" else None)


# ------------------------------------------------------------------------------------ the check alone


@dataclass
class IntentRun:
    """:func:`check_plan_intent`'s outcome (a plain object for the benchmarks, not a published result).

    ``status``: ``checked`` (see ``intent_check``), ``off`` (the agents' option ``intent_check`` is
    off: nothing ran), ``needs_input`` (a goal revision asks the user: call again with ``answers``)."""

    workspace: str
    status: Literal["checked", "off", "needs_input"]
    intent_check: IntentCheck | None
    solved: Any  # ops.planning_ops.SolveOutcome: the plan after the check (the revised one when revised)
    questions: list[Question] = field(default_factory=list)
    stages: list[StageOutcome] = field(default_factory=list)
    adaptations: list[AdaptationRecord] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    llm_usage: UsageSnapshot = field(default_factory=UsageSnapshot)


async def check_plan_intent(rt: Runtime, workspace: str, *, solved: Any = None,
                            answers: Mapping[str, Any] | None = None, services: LLMServices | None = None,
                            progress: ProgressFn | None = None, elicit: ElicitFn | None = None,
                            timeout_s: float | None = None) -> IntentRun:
    """plan_task's plan-intent check on a plan solved elsewhere (``solved``: a
    ``planning_ops.solve`` outcome of the workspace's current model), with the same loop: a
    violation goes back to the Goal Generator, the task is solved again (``timeout_s`` per solve),
    bounded by the recursion limit. When a revision must ask the user, the result is
    ``needs_input``; the call with ``answers`` continues that revision (the check is not repeated).
    The agents' memory is saved whatever happens."""
    (services or rt.llm).require()
    rt.store.get(workspace)
    call = Call(rt, workspace, progress=progress, elicit=elicit, services=services)
    call.solve_timeout = timeout_s

    def result(status: str, questions: list[Question] | None = None) -> IntentRun:
        s = call.session
        return IntentRun(workspace=workspace, status=status, intent_check=call.intent, solved=call.solved,
                         questions=list(questions or []), stages=trim_outcomes(s.outcomes), adaptations=s.adaptations,
                         notes=s.notes, llm_usage=call.usage)

    async def body() -> IntentRun:
        pending, still = call.resume(answers, None) if answers else (None, [])
        if still:
            return result("needs_input", still)
        if pending is not None:
            await call.run(pending.steps, pending.origin, pending)
        elif not call.session.options.intent_check:
            call.solved = solved
            return result("off")
        else:
            if solved is None:
                raise InvalidInput("check_plan_intent needs the solve outcome to check (or answers to pending "
                                   "questions)")
            call.solved = solved
            await call.run([{"check": True}], "check_plan_intent")
        if call.pending is not None:
            return result("needs_input", call.pending.questions)
        return result("checked")

    return await guarded(call, body)