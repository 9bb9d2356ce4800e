"""LLM mode: the TAPAS agents behind generate_* (with `description`), the adaptation tools and
``plan_task``. Plain async functions (no MCP); the server layer adds progress and elicitation.

Backends: the runtime's :class:`~tapas_mcp.ops.runtime.LLMServices` (``rt.llm``), or the
``services`` given to a call (a benchmark comparing models).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field

from tapas_mcp.agents.models import (
    AdaptationRecord,
    NeedsInput,
    Question,
    StageOutcome,
)
from tapas_mcp.agents.session import STATE_KEY, AgentMemory, AgentSession, ElicitFn, PendingInput, ProgressFn
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.llm import LLMBackend, MeteredBackend, UsageMeter, UsageSnapshot
from tapas_mcp.ops.models import AuthoringResult, _Out
from tapas_mcp.ops.runtime import LLMServices, Runtime, update_state
from tapas_mcp.planning import api
from tapas_mcp.results import SolveResult

__all__ = [
    "LLMAuthoringResult",
    "AdaptationResult",
    "PlanTaskResult",
    "generate_stage",
    "request_change",
    "plan_task",
    "load_memory",
    "ADAPTATION_TOOLS",
]

ADAPTATION_TOOLS = ("missing_or_incorrect_fluent", "action_modification", "missing_objects")
MAX_DIFF_CHARS = 6000


# ------------------------------------------------------------------------------------ results


class LLMAuthoringResult(AuthoringResult):
    """An AuthoringResult of LLM mode: what the agents did, questions for the user, LLM usage."""

    mode: Literal["client_code", "llm"] = "llm"
    status: Literal["accepted", "accepted_below_threshold", "unchanged", "needs_input", "invalid", "not_run"] = Field(
        default="accepted",
        description="accepted_below_threshold: the critic's iteration limit was reached, the latest valid answer "
                    "was used; needs_input: answer `questions` and call again with `answers`")
    questions: list[Question] = Field(default_factory=list, description="facts the agents need from the user")
    stages: list[StageOutcome] = Field(default_factory=list, description="every generation in this call, in order")
    adaptations: list[AdaptationRecord] = Field(default_factory=list, description="tool-mediated change requests")
    notes: list[str] = Field(default_factory=list)
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot, description="LLM calls and tokens of this call")
    resources: list[str] = Field(default_factory=list, description="URIs with the full code")


class AdaptationResult(_Out):
    """Outcome of a change request (missing_or_incorrect_fluent, action_modification, missing_objects)."""

    workspace: str
    tool: str
    target: str
    decision: Literal["applied", "rejected", "failed", "refused_recursion_limit", "needs_input"]
    reason: str = ""
    version: int | None = Field(default=None, description="the target's version after the request")
    diff: str | None = None
    stages: list[StageOutcome] = Field(default_factory=list, description="the change and the regenerated later stages")
    adaptations: list[AdaptationRecord] = Field(default_factory=list)
    questions: list[Question] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    next_step: str | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)


class PlanTaskResult(_Out):
    """plan_task: formulated (three stages), solved and validated, or what is missing."""

    workspace: str
    created_workspace: bool = False
    status: Literal["solved", "unsolvable", "timeout", "unsupported", "error", "needs_input", "invalid"]
    versions: dict[str, int] = Field(default_factory=dict)
    stages: list[StageOutcome] = Field(default_factory=list)
    adaptations: list[AdaptationRecord] = Field(default_factory=list)
    questions: list[Question] = Field(default_factory=list)
    solve: SolveResult | None = None
    plan_truncated: bool = False
    plan_id: int | None = None
    notes: list[str] = Field(default_factory=list)
    next_step: str | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)
    elapsed_s: float = 0.0


# ------------------------------------------------------------------------------------ memory


def load_memory(rt: Runtime, ws: str) -> AgentMemory:
    """The workspace's short-term agent context (empty when none)."""
    raw = rt.store.get_state(ws).state.get(STATE_KEY)
    return AgentMemory.model_validate(raw) if isinstance(raw, dict) else AgentMemory()


def _save_memory(rt: Runtime, ws: str, memory: AgentMemory, base: AgentMemory) -> None:
    """Write ``memory`` (loaded as ``base``) under the state's version: a concurrent writer's
    changes to the other keys are kept, and its changes to the agents' memory are merged."""

    def change(raw: Any) -> dict[str, Any]:
        theirs = AgentMemory.model_validate(raw) if isinstance(raw, dict) else AgentMemory()
        return (memory if theirs == base else memory.rebase(base, theirs)).model_dump(mode="json")

    update_state(rt.store, ws, STATE_KEY, change)


def _resources(ws: str) -> list[str]:
    base = f"tapas://workspaces/{ws}/"
    return [base + n for n in ("domain.py", "initial_state.py", "goal.py", "history", "plan")]


def _trim(outcomes: list[StageOutcome]) -> list[StageOutcome]:
    out = []
    for o in outcomes:
        if o.diff and len(o.diff) > MAX_DIFF_CHARS:
            o = o.model_copy(update={"diff": o.diff[:MAX_DIFF_CHARS] + "\n... (full diff: the history resource)"})
        out.append(o)
    return out


# ------------------------------------------------------------------------------------ the runner


class _Call:
    """One LLM-mode call: session + memory + usage, saved at the end whatever happens."""

    def __init__(self, rt: Runtime, ws: str, *, progress: ProgressFn | None, elicit: ElicitFn | None,
                 services: LLMServices | None = None, sampling_bridge: Any = None) -> None:
        self.rt = rt
        self.ws = ws
        self.services = services or rt.llm
        self.services.require()
        self.call_meter = UsageMeter()
        backends: dict[str, LLMBackend] = {}

        def backend_for(agent: str) -> LLMBackend:
            if agent not in backends:
                backends[agent] = MeteredBackend(self.services.backend(agent, sampling_bridge=sampling_bridge),
                                                 self.call_meter, agent=agent)
            return backends[agent]

        memory = load_memory(rt, ws)
        self.base_memory = memory.model_copy(deep=True)
        self.session = AgentSession(rt, ws, backend_for, self.services.options, memory=memory,
                                    progress=progress, elicit=elicit)
        self.pending: PendingInput | None = None

    @property
    def usage(self) -> UsageSnapshot:
        return self.call_meter.snapshot()

    async def run(self, steps: list[str], origin: str) -> dict[str, Any]:
        """Run stages (and 'solve') in order; a NeedsInput stores the pending questions."""
        out: dict[str, Any] = {"solve": None, "failed": None}
        s = self.session
        try:
            for i, step in enumerate(steps):
                if step == "solve":
                    from tapas_mcp.ops import planning_ops

                    await s.progress("solver: computing and validating a plan")
                    out["solve"] = await planning_ops.solve(self.rt, workspace=self.ws)
                    continue
                outcome = await s.run_stage(step, None)
                if outcome.status == "invalid":
                    out["failed"] = outcome
                    break
        except NeedsInput as q:
            after = [] if step == q.stage else [step]
            self.pending = PendingInput(agent=q.agent, stage=q.stage, questions=q.questions,
                                        then=after + steps[i + 1:], origin=origin)
            s.memory.pending = self.pending
            s.memory.event(f"{q.agent} asked the user: {', '.join(x.id for x in q.questions)}")
        return out

    def finish(self, exc: BaseException | None = None) -> None:
        try:
            _save_memory(self.rt, self.ws, self.session.memory, self.base_memory)
        except TapasError:
            pass
        if isinstance(exc, TapasError):
            exc.details = {**(exc.details or {}), "workspace": self.ws,
                           "llm_usage": self.usage.model_dump(mode="json"),
                           "versions": self.rt.store.current_versions(self.ws)}


def _apply_answers(memory: AgentMemory, answers: Mapping[str, Any] | None) -> list[Question]:
    """Record answers as facts; returns the pending questions still unanswered."""
    if answers:
        if not isinstance(answers, Mapping):
            raise InvalidInput("answers must be an object {question id: value}")
        pending_q = {q.id: q for q in (memory.pending.questions if memory.pending else [])}
        for k, v in answers.items():
            memory.facts[str(k)] = v
            if k in pending_q:
                memory.questions[str(k)] = pending_q[k].question
    if memory.pending is None:
        return []
    return [q for q in memory.pending.questions if q.id not in memory.facts]


def _steps_for_resume(memory: AgentMemory) -> list[str]:
    p = memory.pending
    memory.pending = None
    return [p.stage, *p.then] if p else []


async def generate_stage(rt: Runtime, stage: str, description: str | None, *, workspace: str | None = None,
                         answers: Mapping[str, Any] | None = None, progress: ProgressFn | None = None,
                         elicit: ElicitFn | None = None, services: LLMServices | None = None,
                         sampling_bridge: Any = None) -> LLMAuthoringResult:
    """LLM mode of generate_domain / generate_initial_state / generate_goal.

    With ``answers`` for a workspace that has pending questions, the interrupted chain resumes
    (the pending stage, then what came after it). Otherwise the stage's generator writes the
    stage from ``description`` (or from its stored description and current code).
    """
    if stage not in api.STAGES:
        raise InvalidInput(f"unknown stage {stage!r}", hint="one of: domain, initial_state, goal")
    (services or rt.llm).require()
    started = time.perf_counter()
    info, created = rt.store.ensure(workspace)
    ws = info.id
    call = _Call(rt, ws, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    mem = call.session.memory
    failure: BaseException | None = None
    try:
        still = _apply_answers(mem, answers)
        if still:
            return _authoring(call, stage, created, started, status="needs_input", questions=still,
                              next_step="answer the remaining questions (call again with `answers`)")
        versions = rt.store.current_versions(ws)
        if mem.pending is not None and answers:
            steps = _steps_for_resume(mem)
            call.session.note(f"resuming after the user's answers: {', '.join(steps)}")
        else:
            missing = [s for s in api.STAGES[: api.STAGES.index(stage)] if s not in versions]
            if missing:
                return _authoring(call, stage, created, started, status="not_run",
                                  next_step=f"first create the {missing[0]} (generate_{missing[0]})")
            if description:
                mem.descriptions[stage] = description
            elif stage not in mem.descriptions and stage not in versions:
                raise InvalidInput(f"no description for the {stage}", hint="pass `description` (natural language)")
            steps = [stage]
        out = await call.run(steps, origin=f"generate_{stage}")
    except BaseException as exc:
        failure = exc
        raise
    finally:
        call.finish(failure)
    if call.pending is not None:
        return _authoring(call, stage, created, started, status="needs_input", questions=call.pending.questions,
                          next_step=f"answer the questions and call generate_{stage} again with `answers` "
                                    "({id: value}) and the same workspace")
    failed: StageOutcome | None = out["failed"]
    return _authoring(call, stage, created, started, status="invalid" if failed else None,
                      issues=failed.issues if failed else [])


def _authoring(call: _Call, stage: str, created: bool, started: float, *, status: str | None,
               questions: list[Question] | None = None, next_step: str | None = None, issues=None) -> LLMAuthoringResult:
    s = call.session
    rt, ws = call.rt, call.ws
    mine = [o for o in s.outcomes if o.stage == stage]
    last = mine[-1] if mine else None
    versions = rt.store.current_versions(ws)
    if status is None:
        status = last.status if last else "not_run"
    summary = None
    latest = rt.store.latest_build(ws)
    if latest is not None and latest.ok and status not in ("needs_input", "not_run"):
        from tapas_mcp.results import ModelSummary

        summary = ModelSummary.model_validate(latest.build["summary"]) if latest.build.get("summary") else None
    if next_step is None:
        nxt = {"domain": "generate_initial_state", "initial_state": "generate_goal", "goal": "solve"}[stage]
        next_step = (f"fix the description or pass code: the {stage} did not pass the checks" if status == "invalid"
                     else f"call {nxt} with the workspace")
    accepted = status in ("accepted", "accepted_below_threshold", "unchanged")
    return LLMAuthoringResult(
        workspace=ws, created_workspace=created, stage=stage, accepted=accepted, version=versions.get(stage),
        unchanged=status == "unchanged", diff=(last.diff[:MAX_DIFF_CHARS] if last and last.diff else None),
        issues=list(issues or []), summary=summary, next_step=next_step, status=status,
        questions=list(questions or []), stages=_trim(s.outcomes), adaptations=s.adaptations, notes=s.notes,
        llm_usage=call.usage, resources=_resources(ws), elapsed_s=time.perf_counter() - started,
    )


_ARGS = {
    "missing_or_incorrect_fluent": ("fluent_name", "fluent_description"),
    "action_modification": ("action_name", "change_description"),
    "missing_objects": ("object_type", "object_description"),
}


async def request_change(rt: Runtime, tool: str, workspace: str, arguments: Mapping[str, str], *,
                         progress: ProgressFn | None = None, elicit: ElicitFn | None = None,
                         services: LLMServices | None = None, sampling_bridge: Any = None) -> AdaptationResult:
    """The outer client's change request: the upstream agent applies or rejects it, and the later
    stages that exist are regenerated against the new version (same semantics as the agents' tools)."""
    if tool not in _ARGS:
        raise InvalidInput(f"unknown adaptation tool {tool!r}", hint=f"one of {', '.join(_ARGS)}")
    keys = _ARGS[tool]
    missing = [k for k in keys if not str(arguments.get(k) or "").strip()]
    if missing:
        raise InvalidInput(f"{tool} needs {', '.join(missing)}")
    (services or rt.llm).require()
    rt.store.get(workspace)
    target = "initial_state" if tool == "missing_objects" else "domain"
    call = _Call(rt, workspace, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    s = call.session
    rec = None
    failure: BaseException | None = None
    try:
        if s.code(target) is None:
            raise InvalidInput(f"workspace {workspace} has no {target} to change",
                               hint=f"create it first with generate_{target}")
        try:
            rec, _ = await s.request(tool, "client", {k: str(arguments[k]) for k in keys})
        except NeedsInput as q:
            later = [st for st in api.STAGES[api.STAGES.index(q.stage) + 1:] if s.code(st) is not None]
            call.pending = PendingInput(agent=q.agent, stage=q.stage, questions=q.questions, then=later, origin=tool)
            s.memory.pending = call.pending
    except BaseException as exc:
        failure = exc
        raise
    finally:
        call.finish(failure)
    rec = rec or next((a for a in s.adaptations if a.requester == "client"), None)
    if call.pending is not None:
        decision, next_step = "needs_input", ("the change was applied; answer the questions, then call plan_task "
                                              f"(or generate_{call.pending.stage}) with the workspace and `answers`")
    else:
        decision = rec.decision if rec else "failed"
        next_step = "call solve with the workspace" if decision == "applied" else None
    return AdaptationResult(
        workspace=workspace, tool=tool, target=target, decision=decision, reason=rec.reason if rec else "",
        version=rt.store.current_versions(workspace).get(target),
        diff=(rec.diff[:MAX_DIFF_CHARS] if rec and rec.diff else None), stages=_trim(s.outcomes),
        adaptations=s.adaptations, questions=call.pending.questions if call.pending else [], notes=s.notes,
        next_step=next_step, llm_usage=call.usage, resources=_resources(workspace),
    )


MAX_PLAN_STEPS = 300


async def plan_task(rt: Runtime, domain_description: str | None, initial_state_description: str | None,
                    goal_description: str | None, *, workspace: str | None = None,
                    answers: Mapping[str, Any] | None = None, progress: ProgressFn | None = None,
                    elicit: ElicitFn | None = None, services: LLMServices | None = None,
                    sampling_bridge: Any = None) -> PlanTaskResult:
    """Domain, initial state and goal from natural language, then solve and validate, in one call.

    A follow-up call with ``answers`` (and the workspace) resumes after questions to the user.
    """
    (services or rt.llm).require()
    started = time.perf_counter()
    info, created = rt.store.ensure(workspace)
    ws = info.id
    call = _Call(rt, ws, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
    mem = call.session.memory
    failure: BaseException | None = None
    try:
        still = _apply_answers(mem, answers)
        if still:
            return _plan_result(call, created, started, "needs_input", None, questions=still)
        if mem.pending is not None and answers:
            steps = _steps_for_resume(mem)
            if "solve" not in steps:
                steps.append("solve")
        else:
            given = {"domain": domain_description, "initial_state": initial_state_description,
                     "goal": goal_description}
            for st, d in given.items():
                if d:
                    mem.descriptions[st] = d
            lacking = [st for st in api.STAGES if st not in mem.descriptions]
            if lacking:
                raise InvalidInput(f"plan_task needs a description of the {lacking[0]}",
                                   hint="pass domain_description, initial_state_description and goal_description")
            steps = [*api.STAGES, "solve"]
        out = await call.run(steps, origin="plan_task")
    except BaseException as exc:
        failure = exc
        raise
    finally:
        call.finish(failure)
    if call.pending is not None:
        return _plan_result(call, created, started, "needs_input", None, questions=call.pending.questions)
    if out["failed"] is not None:
        return _plan_result(call, created, started, "invalid", None)
    solved = out["solve"]
    return _plan_result(call, created, started, solved.result.status if solved else "invalid", solved)


def _plan_result(call: _Call, created: bool, started: float, status: str, solved, *,
                 questions: list[Question] | None = None) -> PlanTaskResult:
    s = call.session
    result = solved.result if solved else None
    truncated = False
    if result is not None and len(result.plan) > MAX_PLAN_STEPS:
        result = result.model_copy(update={"plan": result.plan[:MAX_PLAN_STEPS]})
        truncated = True
    next_step = {
        "needs_input": "answer the questions: call plan_task again with `answers` and the workspace",
        "invalid": "a stage did not pass the checks: see `stages`; refine the descriptions or pass code",
        "solved": None,
    }.get(status, "see the solve result; inspect the model via the resources")
    return PlanTaskResult(
        workspace=call.ws, created_workspace=created, status=status, versions=call.rt.store.current_versions(call.ws),
        stages=_trim(s.outcomes), adaptations=s.adaptations, questions=list(questions or []), solve=result,
        plan_truncated=truncated, plan_id=solved.plan_id if solved else None, notes=s.notes, next_step=next_step,
        llm_usage=call.usage, resources=_resources(call.ws), elapsed_s=time.perf_counter() - started,
    )
