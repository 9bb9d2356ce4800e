"""One LLM-mode call: the agents' session over the workspace, its metered backends and usage, the
steps it runs (stages, change requests, solve and check) and their suspension: when an agent must
ask and the user cannot be asked now, the remaining steps, the suspended conversations and the
questions are stored in the workspace state (one atomic, versioned write) under a resume token;
a later call with the answers claims that work atomically and continues it. The memory is saved
at the end whatever happens (:func:`guarded`)."""

from __future__ import annotations

import secrets
from collections.abc import Mapping
from typing import Any

from tapas_mcp.agents.generators import GENERATORS
from tapas_mcp.agents.intent import IntentCheck
from tapas_mcp.agents.models import NeedsInput, PendingInput, Question, StageOutcome
from tapas_mcp.agents.session import AgentMemory, AgentSession, ElicitFn, ProgressFn
from tapas_mcp.errors import Conflict, InvalidInput, TapasError
from tapas_mcp.llm import LLMBackend, MeteredBackend, UsageMeter, UsageSnapshot
from tapas_mcp.ops import debug_ops, planning_ops
from tapas_mcp.ops.agent_state import load_memory
from tapas_mcp.ops.llm.intent import INTENT_KEY, IntentLoop
from tapas_mcp.ops.llm.port import OpsWorkspace, save_memory
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.ops.state import StoredState, update_state

__all__ = ["Call", "CallServices", "guarded"]


class CallServices:
    """The LLM services as one agents' call sees them: its metered backends (the solver-debugger's
    LLM calls count in the call's usage)."""

    configured = True

    def __init__(self, call: "Call") -> None:
        self._call = call
        self.meter = call.call_meter
        self.options = call.services.options

    def require(self) -> None:
        pass

    def backend(self, agent: str, **_: Any) -> LLMBackend:
        return self._call.backend_for(agent)


class Call:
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
        self.session.workspace.services = CallServices(self)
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
                        self.solved = await self.solve()
                    if s.options.intent_check:
                        before = self.call_meter.snapshot()
                        try:
                            await IntentLoop(self).run()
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

    async def solve(self) -> Any:
        """Solve the workspace's model; a model without a plan (unsolvable, or a timeout: its result
        explains what was tried and whether the goals are reachable ignoring deletes) goes to the
        solver-debugger, whose fix (a new version by ``debugger``) is solved again."""
        out = await planning_ops.solve(self.rt, workspace=self.ws, timeout_s=self.solve_timeout)
        status = out.result.status
        if not debug_ops.goes_to_debugger(out):
            return out
        await self.session.progress(f"solver-debugger: the solve ended {status}; revising the formulation")
        out, failed = await debug_ops.debug_for_agents(self.rt, self.ws, out, services=CallServices(self),
                                                       timeout_s=self.solve_timeout)
        if failed is not None:
            self.session.note(f"solver-debugger after {status}: could not run ({failed})")
            return out
        dbg = self.debug = out.debug
        self.session.note(f"solver-debugger after {status}: {dbg.outcome} in {len(dbg.rounds)} round(s)"
                          + (f"; now {out.result.status}" if dbg.outcome == "fixed" else ""))
        return out


    def finish(self, exc: BaseException | None = None) -> None:
        try:
            save_memory(self.rt, self.ws, self.session.memory, self.base_memory)
        except TapasError as err:
            if self.pending is not None and exc is None:  # never name a suspension that was not stored
                raise TapasError(f"the agents' questions could not be stored: {err.message}",
                                 code="internal_error", hint="retry the call, or pass the missing facts in the "
                                                             "descriptions") from None
        if isinstance(exc, TapasError):
            exc.details = {**(exc.details or {}), "workspace": self.ws,
                           "llm_usage": self.usage.model_dump(mode="json"),
                           "versions": self.rt.store.current_versions(self.ws)}


async def guarded(call: Call, body):
    """Run ``body()``; the memory is saved whatever happens (errors carry usage and versions)."""
    failure: BaseException | None = None
    try:
        return await body()
    except BaseException as exc:
        failure = exc
        raise
    finally:
        call.finish(failure)

