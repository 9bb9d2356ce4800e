"""LLM mode: the TAPAS agents behind generate_* (with `description`), the adaptation tools and
``plan_task``. Plain async functions (no MCP); the server layer adds progress and the ways of
asking the user.

Backends: the runtime's :class:`~tapas_mcp.ops.runtime.LLMServices` (``rt.llm``), or the
``services`` given to a call (a benchmark comparing models). The agents reach the workspace through
:class:`OpsWorkspace` (their :class:`~tapas_mcp.agents.models.ModelWorkspace`).

Questions: when an agent must ask and the user cannot be asked now, the call ends with
``needs_input``; the questions, the suspended conversations and the remaining steps are stored in
the workspace state (one atomic, versioned write) under a ``resume`` token. A later call with
``answers`` (optionally naming the token) continues the same conversations: the answers become the
result of the pending ``ask_user`` call, completed generations are not repeated, and a pending
change request is applied or rejected.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import anyio
from pydantic import Field, PrivateAttr, ValidationError

from tapas_mcp.agents.generators import GENERATORS
from tapas_mcp.agents.intent import (
    IntentCheck,
    IntentChecker,
    IntentRound,
    IntentVerdict,
    Simulation,
    evidence,
    revision,
)
from tapas_mcp.agents.models import (
    ADAPTATION_REQUESTS,
    AdaptationRecord,
    Commit,
    MemoryVerdict,
    NeedsInput,
    PendingInput,
    Question,
    StageOutcome,
)
from tapas_mcp.agents.session import AgentMemory, AgentSession, ElicitFn, ProgressFn
from tapas_mcp.errors import Conflict, InvalidInput, TapasError
from tapas_mcp.llm import (
    LLMBackend,
    LLMError,
    LLMUnavailable,
    MeteredBackend,
    SamplingRequest,
    SamplingResult,
    UsageMeter,
    UsageSnapshot,
)
from tapas_mcp.ops.agent_state import WorkspaceReader, load_memory
from tapas_mcp.ops.authoring import NEXT_STEP, snapshot, submit_stage
from tapas_mcp.ops.models import AuthoringResult, DebugResult, DomainUpdate, _Out
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.ops.state import StoredState, update_state
from tapas_mcp.ops.workspace_ops import discard_unused
from tapas_mcp.planning import api
from tapas_mcp.agents.translator import action_signatures, template_instructions
from tapas_mcp.results import STAGES, CodePart, ModelBuild, ModelSummary, PlanStep, SolveResult, Stage

__all__ = [
    "LLMAuthoringResult",
    "AdaptationResult",
    "PlanTaskResult",
    "OpsWorkspace",
    "generate_stage",
    "request_change",
    "plan_task",
    "check_plan_intent",
    "IntentRun",
    "load_memory",
    "ADAPTATION_TOOLS",
    # the agents' and LLM layer's names the server's LLM tools use (the server imports only ops below it)
    "ADAPTATION_REQUESTS",
    "Question",
    "LLMUnavailable",
    "SamplingRequest",
    "SamplingResult",
    "UsageSnapshot",
]

ADAPTATION_TOOLS = tuple(ADAPTATION_REQUESTS)
MAX_DIFF_CHARS = 6000
MAX_PLAN_STEPS = 300

#: recall floor when the LLM judges the candidates (the store's threshold applies without a judge)
RECALL_FLOOR = 0.15
#: the step journal's entry of a plan-intent check whose goal revision is suspended (see _Call.check_intent)
INTENT_KEY = "intent_check"
_RESUME = Field(default=None)  # needs_input: names the suspended work (pass it back with `answers`)


class _Resumable(_Out):
    """A result whose token of the suspended work is kept out of the published schema (tools/list
    stays small); the MCP layer reads it for the MRTR request state."""

    _resume: str | None = PrivateAttr(default=None)

    @property
    def resume(self) -> str | None:
        return self._resume

    def resuming(self, token: str | None) -> "_Resumable":
        self._resume = token
        return self

# ------------------------------------------------------------------------------------ results


class LLMAuthoringResult(AuthoringResult):
    """An AuthoringResult of LLM mode: what the agents did, questions for the user, LLM usage."""

    _resume: str | None = PrivateAttr(default=None)
    resume = _Resumable.resume
    resuming = _Resumable.resuming

    mode: Literal["client_code", "llm"] = "llm"
    status: Literal["accepted", "accepted_below_threshold", "unchanged", "needs_input", "invalid", "not_run"] = Field(
        default="accepted",
        description="accepted_below_threshold: the critic's iteration limit was reached, the best valid answer "
                    "was used; needs_input: answer `questions` and call again with `answers`")
    questions: list[Question] = Field(default_factory=list, description="facts the agents need from the user")
    stages: list[StageOutcome] = Field(default_factory=list, description="every generation in this call, in order")
    adaptations: list[AdaptationRecord] = Field(default_factory=list, description="tool-mediated change requests")
    notes: list[str] = Field(default_factory=list)
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot, description="LLM calls and tokens of this call")
    resources: list[str] = Field(default_factory=list, description="URIs with the full code")


class AdaptationResult(_Resumable):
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
    shared_domain: DomainUpdate | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)


class PlanTaskResult(_Out):
    """plan_task: formulated (three stages), solved and validated, or what is missing."""

    # the LLM usage of the plan-intent check (the checker and the goal revisions it caused), for the
    # benchmarks; kept out of the published schema (tools/list stays small)
    _intent_usage: UsageSnapshot | None = PrivateAttr(default=None)

    @property
    def intent_usage(self) -> UsageSnapshot | None:
        return self._intent_usage

    workspace: str | None  # null: nothing was accepted into the workspace this call created, so none was kept
    created_workspace: bool = False
    status: Literal["solved", "unsolvable", "timeout", "unsupported", "error", "needs_input", "invalid"]
    versions: dict[str, int] = Field(default_factory=dict)
    stages: list[StageOutcome] = Field(default_factory=list)
    adaptations: list[AdaptationRecord] = Field(default_factory=list)
    questions: list[Question] = Field(default_factory=list)
    resume: str | None = _RESUME
    solve: SolveResult | None = None
    intent_check: IntentCheck | None = None  # the plan checked against the text (agents.intent)
    debug: DebugResult | None = None  # the solver-debugger's rounds (the model had no plan: unsolvable, timeout)
    plan_truncated: bool = False
    plan_id: int | None = None
    notes: list[str] = Field(default_factory=list)
    next_step: str | None = None
    shared_domain: DomainUpdate | None = None
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot)
    resources: list[str] = Field(default_factory=list)
    elapsed_s: float = 0.0


# ------------------------------------------------------------------------------------ the agents' workspace


class OpsWorkspace(WorkspaceReader):
    """:class:`~tapas_mcp.agents.models.ModelWorkspace` over a runtime's store, sandbox and memory."""

    def __init__(self, rt: Runtime, workspace: str) -> None:
        super().__init__(rt, workspace)
        self.shared: DomainUpdate | None = None  #: the last domain commit's effect on its shared domain
        self.services: Any = None  #: the call's LLM services (the shared-domain review is counted in its usage)

    async def check(self, stage: Stage, code: str) -> ModelBuild:
        parts, _ = snapshot(self.rt, self.id)
        ordered = [parts[s.value] for s in stage.upstream if s.value in parts]
        return await api.build_model(self.rt.pool, self.rt.settings, [*ordered, CodePart(stage=stage.value, code=code)],
                                     stage.value)

    async def commit(self, stage: Stage, code: str, *, author: str, reason: str) -> Commit:
        res = await submit_stage(self.rt, stage.value, code, workspace=self.id, reason=reason, author=author,
                                 services=self.services)
        if res.shared_domain is not None:
            self.shared = res.shared_domain
        return Commit(accepted=res.accepted, version=res.version, unchanged=res.unchanged, diff=res.diff,
                      issues=res.issues, note=res.next_step,
                      broken_downstream=next((d.stage for d in res.downstream if not d.ok), None))

    async def recall(self, task: str, agent: str, judge: Any = None) -> tuple[list[MemoryVerdict], str]:
        from tapas_mcp.memory.apply import apply_memories

        if agent not in self.rt.settings.memory.agents:
            return [], ""
        store = self.rt.memory_store()
        floor = min(store.threshold, RECALL_FLOOR) if judge is not None else None
        app = await anyio.to_thread.run_sync(
            lambda: apply_memories(task, store, judge, agent=agent, threshold=floor))
        verdicts = [MemoryVerdict(summary=d.summary, score=round(d.score, 3), applied=d.accepted, reason=d.reason)
                    for d in app.retrieved]
        if not app.accepted:
            return verdicts, ""
        block = app.instructions + ("\nThese come from earlier tasks: apply each one that concerns this task "
                                    "(add the goals or constraints it asks for) and ignore those that do not.\n")
        return verdicts, block

    async def simulate(self, plan: list[Any]) -> Simulation:
        from tapas_mcp.ops.planning_ops import model_pddl

        _, d, p, _ = await model_pddl(self.rt, self.id)
        steps = [s if isinstance(s, PlanStep) else PlanStep.model_validate(s) for s in plan]
        raw = await api.simulate_plan(self.rt.pool, self.rt.settings, d, p, steps)
        return Simulation(initial=raw.get("initial") or [], final=raw["facts"], steps=raw.get("steps") or [],
                          truncated=bool(raw.get("truncated")))


def _open(rt: Runtime, workspace: str | None, domain_ref: str | None, stage: str | None = None):
    """``(info, created, shared version or None)``: the call's workspace (``rt.store.ensure``), or a
    new one started from the shared domain ``domain_ref`` (see :func:`tapas_mcp.ops.domain_ops.new_workspace`)."""
    from tapas_mcp.ops import domain_ops

    if domain_ref is not None and workspace is not None:  # a continuation (answers, an MRTR retry) of that start
        link = rt.store.domain_link(workspace)
        if link is not None and link.name == domain_ops.parse_ref(domain_ref)[0]:
            domain_ref = None
    if domain_ref is None:
        return (*rt.store.ensure(workspace), None)
    if workspace is not None or stage == "domain":
        raise InvalidInput("domain_ref starts a new workspace from a shared domain: "
                           + ("omit `workspace`" if workspace is not None else "generate its initial state or "
                              "call plan_task with it, not generate_domain"), details={"field": "domain_ref"})
    info, _, shared = domain_ops.new_workspace(rt, domain_ref)
    return info, True, shared


# ------------------------------------------------------------------------------------ memory


def _save_memory(rt: Runtime, ws: str, memory: AgentMemory, base: AgentMemory) -> None:
    """Write ``memory`` (loaded as ``base``) under the state's version: a concurrent writer's
    changes to the other keys are kept, and its changes to the agents' memory are merged."""

    def change(state: StoredState) -> None:
        theirs = state.memory()
        state.agents = memory if theirs == base else memory.rebase(base, theirs)

    update_state(rt.store, ws, change)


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


class _CallServices:
    """The LLM services as one agents' call sees them: its metered backends (the solver-debugger's
    LLM calls count in the call's usage)."""

    configured = True

    def __init__(self, call: "_Call") -> None:
        self._call = call
        self.meter = call.call_meter
        self.options = call.services.options

    def require(self) -> None:
        pass

    def backend(self, agent: str, **_: Any) -> LLMBackend:
        return self._call.backend_for(agent)


class _Call:
    """One LLM-mode call: session + memory + usage, saved at the end whatever happens.

    A call runs ``steps`` (``{"stage": s}``, ``{"request": tool, "arguments": {...}}``, ``{"solve": true}``);
    a ``NeedsInput`` stores them, from the interrupted one, with the suspended work as ``pending``.
    """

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

        self.backend_for = backend_for

        memory = load_memory(rt, ws)
        self.base_memory = memory.model_copy(deep=True)
        self.session = AgentSession(OpsWorkspace(rt, ws), backend_for, self.services.options, agents=GENERATORS,
                                    memory=memory, progress=progress, elicit=elicit)
        self.session.workspace.services = _CallServices(self)
        self.pending: PendingInput | None = None
        self.solved: Any = None
        self.failed: StageOutcome | None = None
        self.intent: IntentCheck | None = None
        self.solve_timeout: float | None = None
        self.check_usage: UsageSnapshot | None = None  # what the plan-intent check's LLM calls used
        self.debug: Any = None  # the last solver-debugger run (ops.debug_ops.DebugResult)

    @property
    def memory(self) -> AgentMemory:
        return self.session.memory

    @property
    def usage(self) -> UsageSnapshot:
        return self.call_meter.snapshot()

    def resume(self, answers: Mapping[str, Any] | None, token: str | None) -> tuple[PendingInput | None, list[Question]]:
        """Record ``answers``; returns (the pending work to continue, or None; questions still unanswered).

        A ``token`` that does not name this workspace's pending work, and pending work whose model
        changed since it was suspended, are errors (the stale work is discarded)."""
        mem = self.memory
        pending = mem.pending
        if token is not None and (pending is None or pending.token != token):
            raise InvalidInput(f"the resume token does not name the pending questions of workspace {self.ws}",
                               hint="it is stale (already answered or replaced) or from another workspace; "
                                    "call again without it", details={"resume": token})
        if answers:
            if not isinstance(answers, Mapping):
                raise InvalidInput("answers must be an object {question id: value}")
            asked = {q.id: q for q in (pending.questions if pending else [])}
            for k, v in answers.items():
                mem.facts[str(k)] = v
                if k in asked:
                    mem.questions[str(k)] = asked[k].question
        if pending is None or not (answers or token):
            return None, []
        still = [q for q in pending.questions if q.id not in mem.facts]
        if still:
            self.pending = pending  # still waiting (the result names it)
            return None, still
        now = self.rt.store.current_versions(self.ws)
        if any(now.get(k) != v for k, v in pending.versions.items()):
            mem.pending = None
            raise Conflict(f"workspace {self.ws} changed since the questions were asked ({pending.versions} -> {now}); "
                           "the suspended work was discarded", hint="call again to start over (the answers are kept)")
        self._claim(pending.token)
        mem.pending = None
        self.session.note(f"resuming {pending.origin} after the user's answers")
        return pending, []

    def _claim(self, token: str) -> None:
        """Take the pending work out of the workspace state atomically, so that two calls cannot
        continue the same conversations."""
        claimed: dict[str, Any] = {}

        def change(state: StoredState) -> None:
            now = state.memory()
            if now.pending is None or now.pending.token != token:
                raise InvalidInput(f"the pending questions of workspace {self.ws} are already being answered",
                                   hint="wait for that call's result", details={"resume": token})
            now.pending = None
            state.agents = claimed["memory"] = now

        update_state(self.rt.store, self.ws, change)
        self.base_memory = claimed["memory"]

    async def run(self, steps: list[dict[str, Any]], origin: str, pending: PendingInput | None = None) -> None:
        """Run ``steps`` in order (the first one continuing ``pending``); a NeedsInput stores them."""
        s = self.session
        for i, step in enumerate(steps):
            s.begin_step(pending if i == 0 else None)
            try:
                if "solve" in step or "check" in step:
                    # "solve": solve, then check; "check": check the given plan (check_plan_intent). A step
                    # resumed inside a goal revision continues the check (its state is in the journal)
                    if INTENT_KEY not in s.journal and ("solve" in step or self.solved is None):
                        await s.progress("solver: computing and validating a plan")
                        self.solved = await self._solve()
                    if s.options.intent_check:
                        before = self.call_meter.snapshot()
                        try:
                            await self.check_intent()
                        finally:
                            self.check_usage = self.call_meter.snapshot().since(before)
                elif "request" in step:
                    await s.request(step["request"], "client", step["arguments"])
                else:
                    outcome = await s.run_stage(step["stage"], None)
                    if outcome.status == "invalid":
                        self.failed = outcome
                        return
            except NeedsInput as q:
                self.pending = PendingInput(
                    token=secrets.token_urlsafe(12), agent=q.agent, stage=q.stage, questions=q.questions,
                    origin=origin, steps=steps[i:], requests=s.step_requests, journal=s.journal, frames=q.frames,
                    versions=self.rt.store.current_versions(self.ws))
                s.memory.pending = self.pending
                s.memory.event(f"{q.agent} asked the user: {', '.join(x.id for x in q.questions)}")
                return

    async def _solve(self) -> Any:
        """Solve the workspace's model; a model without a plan (unsolvable, or a timeout: its result
        explains what was tried and whether the goals are reachable ignoring deletes) goes to the
        solver-debugger, whose fix (a new version by ``debugger``) is solved again."""
        from tapas_mcp.ops import debug_ops, planning_ops

        out = await planning_ops.solve(self.rt, workspace=self.ws, timeout_s=self.solve_timeout)
        status = out.result.status
        if not debug_ops.goes_to_debugger(out):
            return out
        await self.session.progress(f"solver-debugger: the solve ended {status}; revising the formulation")
        out, failed = await debug_ops.debug_for_agents(self.rt, self.ws, out, services=_CallServices(self),
                                                       timeout_s=self.solve_timeout)
        if failed is not None:
            self.session.note(f"solver-debugger after {status}: could not run ({failed})")
            return out
        dbg = self.debug = out.debug
        self.session.note(f"solver-debugger after {status}: {dbg.outcome} in {len(dbg.rounds)} round(s)"
                          + (f"; now {out.result.status}" if dbg.outcome == "fixed" else ""))
        return out

    async def check_intent(self) -> None:
        """The plan against the user's text: simulate, check; a violation goes back to the Goal
        Generator and the task is solved again, bounded by the recursion limit (each revision
        counts as one agent-to-agent request).

        Before each revision the check's state (counts, history, the verdicts that caused the
        revisions) is written to the step's journal: when the Goal Generator's revision must ask
        the user, the resumed step replays the revisions (their generations are in the journal, the
        suspended one continues its conversation) instead of solving and checking again."""
        s = self.session
        saved = s.journal.get(INTENT_KEY)
        check = IntentCheck.model_validate(saved["check"]) if saved else IntentCheck(verdict="not_run")
        verdicts = [IntentVerdict.model_validate(v) for v in saved["verdicts"]] if saved else []
        self.intent = check
        for rounds, verdict in enumerate(verdicts, 1):  # revisions made (the last one suspended) before the answers
            if not await self._revise(check, verdict, rounds, solve=rounds == len(verdicts)):
                return
        checker = IntentChecker(s)
        while (verdict := await self._check_round(checker, check)) is not None:
            check.revisions += 1
            verdicts.append(verdict)
            s.journal[INTENT_KEY] = {"check": check.model_dump(mode="json"),
                                     "verdicts": [v.model_dump(mode="json") for v in verdicts]}
            await s.progress(f"intent checker: {len(check.violated)} violated requirement(s); revising the goal")
            if not await self._revise(check, verdict, check.rounds, solve=True):
                return

    async def _check_round(self, checker: IntentChecker, check: IntentCheck) -> IntentVerdict | None:
        """One check of the current plan: the verdict when the goal must be revised, else None (the
        check's verdict and note are set)."""
        s, opts = self.session, self.session.options
        res = self.solved.result
        if res.status != "solved" or not (res.validation and res.validation.valid):
            check.note = f"no valid plan to check (solve: {res.status})"
            if check.rounds:
                check.verdict = "violated"
            return None
        latest = self.rt.store.latest_build(self.ws)
        summary = latest.build.get("summary") if latest is not None else None
        await s.progress(f"intent checker: simulating the plan ({len(res.plan)} steps) and checking it")
        sim = await s.workspace.simulate(res.plan)
        try:
            verdict = await checker.check(
                descriptions={st.value: self.memory.descriptions.get(st.value, "") for st in Stage},
                instructions=template_instructions(res.plan, action_signatures(summary)), simulation=sim,
                goals=list((summary or {}).get("goals") or []))
        except LLMError as exc:  # the plan is valid and stored: report that it went unchecked
            check.verdict = "not_run"
            check.note = f"the intent checker failed ({exc.code}: {exc.message[:200]}); the plan was not checked"
            s.note(f"intent check: {check.note}")
            return None
        check.rounds += 1
        check.history.append(IntentRound(goal_version=s.version(Stage.GOAL), plan_length=len(res.plan),
                                         score=verdict.score, violated=verdict.violated,
                                         steps=[f.text() for f in verdict.steps],
                                         unsettled=[u.effect for u in verdict.unsettled],
                                         feedback=verdict.feedback, final_state=sim.final[:200]))
        check.violated = verdict.problems() or ([] if verdict.ok(opts.tau) else [verdict.feedback or "score below τ"])
        if verdict.ok(opts.tau):
            check.verdict = "revised" if check.revisions else "satisfied"
            return None
        if s.requests >= opts.recursion_limit:
            check.verdict = "violated"
            check.note = (f"recursion limit {opts.recursion_limit} reached after {check.revisions} goal "
                          f"revision(s): the plan still violates {len(check.violated)} requirement(s)")
            s.note(f"intent check: {check.note}")
            return None
        return verdict

    async def _revise(self, check: IntentCheck, verdict: IntentVerdict, rounds: int, *, solve: bool) -> bool:
        """The Goal Generator revises after ``verdict`` (first asking the user about the side effects the
        check found unsettled; a change request it makes carries the flawed steps); then (``solve``) the
        task is solved again. False when the revised goal fails its checks (the last committed goal is kept)."""
        s = self.session
        s.requests += 1
        instruction = await revision(s, verdict, rounds)
        s.findings = evidence(verdict, rounds) or None
        try:
            out = await s.run_stage(Stage.GOAL, None, instruction=instruction)
        finally:
            s.findings = None
        if out.status == "invalid":
            check.verdict = "violated"
            check.note = "the revised goal did not pass the checks; the last committed goal is kept"
            if self.solved is None:  # resumed: the plan of the last committed goal
                self.solved = await self._solve()
            return False
        if solve:
            self.solved = await self._solve()
        return True

    def finish(self, exc: BaseException | None = None) -> None:
        try:
            _save_memory(self.rt, self.ws, self.session.memory, self.base_memory)
        except TapasError as err:
            if self.pending is not None and exc is None:  # never name a suspension that was not stored
                raise TapasError(f"the agents' questions could not be stored: {err.message}",
                                 code="internal_error", hint="retry the call, or pass the missing facts in the "
                                                             "descriptions") from None
        if isinstance(exc, TapasError):
            exc.details = {**(exc.details or {}), "workspace": self.ws,
                           "llm_usage": self.usage.model_dump(mode="json"),
                           "versions": self.rt.store.current_versions(self.ws)}


async def _guarded(call: _Call, body):
    """Run ``body()``; the memory is saved whatever happens (errors carry usage and versions)."""
    failure: BaseException | None = None
    try:
        return await body()
    except BaseException as exc:
        failure = exc
        raise
    finally:
        call.finish(failure)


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
    info, created, shared = _open(rt, workspace, domain_ref, stage)
    call = _Call(rt, info.id, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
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
                return result(status="not_run", next_step=f"first create the {missing[0].value} "
                                                          f"(generate_{missing[0].value})")
            if description:
                call.memory.descriptions[stage] = description
            elif stage not in call.memory.descriptions and stage not in versions:
                raise InvalidInput(f"no description for the {stage}", hint="pass `description` (natural language)")
            await call.run([{"stage": stage}], f"generate_{stage}")
        if call.pending is not None:
            return result(status="needs_input", questions=call.pending.questions,
                          next_step=f"answer the questions and call generate_{stage} again with `answers` "
                                    "({id: value}) and the same workspace")
        return result(status="invalid" if call.failed else None, issues=call.failed.issues if call.failed else [])

    res = await _provisional(call, created, body)
    if created and not res.accepted and discard_unused(rt, call.ws, pending=res.status == "needs_input"):
        return res.model_copy(update={"workspace": None, "created_workspace": False, "resources": []})
    return res


async def _provisional(call: _Call, created: bool, body):
    """``_guarded(call, body)``; when it raises and this call created the workspace with nothing
    accepted into it, the workspace is removed and the error no longer names it."""
    try:
        return await _guarded(call, body)
    except BaseException as exc:
        if created and discard_unused(call.rt, call.ws, pending=call.pending is not None) \
                and isinstance(exc, TapasError):
            exc.details = {k: v for k, v in (exc.details or {}).items() if k not in ("workspace", "versions")}
            exc.details["created_workspace"] = False
        raise


def _authoring(call: _Call, stage: Stage, created: bool, started: float, *, status: str | None = None,
               questions: list[Question] | None = None, next_step: str | None = None, issues=None) -> LLMAuthoringResult:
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
    if next_step is None:
        next_step = (f"fix the description or pass code: the {stage.value} did not pass the checks"
                     if status == "invalid" else NEXT_STEP[stage])
    accepted = status in ("accepted", "accepted_below_threshold", "unchanged")
    return LLMAuthoringResult(
        workspace=ws, created_workspace=created, stage=stage.value, accepted=accepted, version=versions.get(stage.value),
        unchanged=status == "unchanged", diff=(last.diff[:MAX_DIFF_CHARS] if last and last.diff else None),
        issues=list(issues or []), summary=summary, next_step=next_step, status=status,
        questions=list(questions or []),
        stages=_trim(s.outcomes), adaptations=s.adaptations, notes=s.notes,
        shared_domain=s.workspace.shared, llm_usage=call.usage, resources=_resources(ws),
        elapsed_s=time.perf_counter() - started,
    ).resuming(call.pending.token if call.pending else None)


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
    call = _Call(rt, workspace, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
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

    await _guarded(call, body)
    rec = next((a for a in s.adaptations if a.requester == "client"), None)
    questions = [q for q in call.pending.questions if q.id not in call.memory.facts] if call.pending else []
    if call.pending is not None:
        decision = "needs_input"
        then = f"call plan_task (or generate_{call.pending.stage}) with the workspace and `answers`"
        next_step = (f"the change was applied; answer the questions, then {then}" if rec is not None else
                     f"the {target.agent} asks first; the change is applied or rejected once you answer: {then}")
    else:
        decision = rec.decision if rec else "failed"
        next_step = "call solve with the workspace" if decision == "applied" else None
    return AdaptationResult(
        workspace=workspace, tool=tool, target=target.value, decision=decision, reason=rec.reason if rec else "",
        version=rt.store.current_versions(workspace).get(target.value),
        diff=(rec.diff[:MAX_DIFF_CHARS] if rec and rec.diff else None), stages=_trim(s.outcomes),
        adaptations=s.adaptations, questions=questions,
        notes=s.notes, next_step=next_step, shared_domain=s.workspace.shared, llm_usage=call.usage,
        resources=_resources(workspace),
    ).resuming(call.pending.token if call.pending else None)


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
    info, created, shared = _open(rt, workspace, domain_ref)
    call = _Call(rt, info.id, progress=progress, elicit=elicit, services=services, sampling_bridge=sampling_bridge)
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


def _plan_result(call: _Call, created: bool, started: float, status: str, *,
                 questions: list[Question] | None = None) -> PlanTaskResult:
    s = call.session
    solved = call.solved if status not in ("needs_input", "invalid") else None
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
    out = PlanTaskResult(
        workspace=call.ws, created_workspace=created, status=status, versions=call.rt.store.current_versions(call.ws),
        stages=_trim(s.outcomes), adaptations=s.adaptations, questions=list(questions or []),
        resume=call.pending.token if call.pending else None, solve=result, intent_check=call.intent, debug=call.debug,
        plan_truncated=truncated, plan_id=solved.plan_id if solved else None, notes=s.notes, next_step=next_step,
        shared_domain=s.workspace.shared, llm_usage=call.usage, resources=_resources(call.ws), elapsed_s=time.perf_counter() - started,
    )
    out._intent_usage = call.check_usage
    return out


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
    call = _Call(rt, workspace, progress=progress, elicit=elicit, services=services)
    call.solve_timeout = timeout_s

    def result(status: str, questions: list[Question] | None = None) -> IntentRun:
        s = call.session
        return IntentRun(workspace=workspace, status=status, intent_check=call.intent, solved=call.solved,
                         questions=list(questions or []), stages=_trim(s.outcomes), adaptations=s.adaptations,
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

    return await _guarded(call, body)
