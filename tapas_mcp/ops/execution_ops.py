"""execute_plan: a workspace's solved plan, executed in a skill world, closed loop (paper §IV-C).

reset the world (scenario, seed, options) -> translate the plan (``translate_ops.translate_plan``)
-> the Action Executor runs each instruction as a sub-goal (the deterministic mapper first; the
LLM, ReAct, for steps it cannot ground unambiguously and for failed skills) -> on a failed step,
re-plan from the observed facts (``replan.replan_from_facts``) and continue with the new plan,
bounded by ``max_replans`` -> the Validator checks the goal (``replan.model_goal_atoms``, mapped
onto the world's vocabulary) against the world facts, and the side effects (changes the goal did
not ask for) are listed; ``retry`` re-plans and runs another attempt with its feedback (bounded by
``max_attempts`` and ``max_replans``), ``critical`` stops. Frames from the world camera (start,
steps, failures, end) become one storyboard PNG (``storyboard.compose_storyboard``), saved in the
workspace's data directory.

Bad input (unknown workspace or world, no plan, an unsolved plan) raises a structured error before
the world is touched. A world that crashes or hangs mid-plan raises ``world_crashed`` /
``world_timeout`` with what was executed so far in ``details``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import anyio
from pydantic import Field

from tapas_mcp.agents.execution import ActionExecutor, StepRecord, WorldView
from tapas_mcp.agents.translator import template_instructions
from tapas_mcp.agents.validator import GoalCheck, Validator, Verdict, WorldChange, check_goal, side_effects
from tapas_mcp.errors import InvalidInput, NotFound, TapasError
from tapas_mcp.llm import LLMBackend, MeteredBackend, UsageMeter, UsageSnapshot
from tapas_mcp.ops import replan as replan_ops
from tapas_mcp.ops import storyboard, translate_ops
from tapas_mcp.ops.models import _Out
from tapas_mcp.ops.replan import REPLAN_MESSAGE
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.results import PlanStep
from tapas_mcp.world.manager import WORLDS, WorldError, WorldManager
from tapas_mcp.world.models import SkillResult

__all__ = ["MAX_ATTEMPTS", "MAX_REPLANS", "ExecutionMetrics", "ExecutionRequest", "ExecutionResult", "ReplanRecord",
           "execute_plan"]

log = logging.getLogger("tapas_mcp.ops.execution")

MAX_REPLANS = 10
MAX_ATTEMPTS = 5
MAX_FRAMES = 16
MAX_STEPS_RUN = 200  # executed steps over all plans of one call

ProgressFn = Callable[[str], Awaitable[None]]
AfterStep = Callable[[StepRecord], Awaitable[None]]


class ReplanRecord(_Out):
    """One re-planning from the observed world facts."""

    number: int = Field(description="1 = the first re-planning of this call")
    trigger: Literal["step_failed", "validator_retry"]
    after_step: str | None = Field(default=None, description="the failed step, when a step failure triggered it")
    reason: str = ""
    status: str = Field(description="the re-planner's status: solved, unsolvable, timeout, error, unmappable")
    plan_id: int | None = None
    steps: list[str] = Field(default_factory=list)
    dropped_facts: list[str] = Field(default_factory=list, description="world facts the model has no fluent for")
    detail: str | None = None


class ExecutionMetrics(_Out):
    skills_run: int = 0
    skills_failed: int = 0
    sim_steps: int = 0
    skill_wall_s: float = Field(default=0.0, description="wall time inside the skills (world process)")
    sim_steps_per_s: float = Field(default=0.0, description="sim_steps / skill_wall_s")
    wall_s: float = Field(default=0.0, description="the whole call")
    frames: int = 0
    steps_run: int = Field(default=0, description="plan steps executed (over all plans and attempts)")
    grounded_by: dict[str, int] = Field(default_factory=dict, description="steps per grounding path "
                                        "(deterministic, llm, llm_recovery, deterministic_fallback)")
    llm_calls_per_step: float = Field(default=0.0, description="executor and validator LLM calls / steps_run")
    s_per_step: float = Field(default=0.0, description="wall_s / steps_run")
    llm_usage: UsageSnapshot = Field(default_factory=UsageSnapshot, description="executor and validator LLM calls")
    translation_usage: UsageSnapshot | None = None


class ExecutionResult(_Out):
    """What execute_plan did: the step log, re-plannings, the validator's verdict, the final facts."""

    workspace: str
    world: str
    scenario: str
    seed: int
    status: Literal["success", "failed", "critical", "partial"] = Field(
        description="success: every goal holds (observed in the world, or judged by the LLM validator where the "
                    "world cannot observe it); partial: the checkable goals hold, some goals are unverified (or "
                    "none was observable and all rest on the LLM's judgement); "
                    "failed: the goal was not reached within the limits; critical: the validator stopped (notify the user)")
    plan_id: int | None = Field(default=None, description="the plan that was executed first")
    mapper: Literal["llm", "deterministic"] = Field(
        default="deterministic", description="llm: an LLM was configured (asked only for steps the mapper could "
                                             "not ground or whose skills failed: steps[].grounded_by)")
    translation_source: str | None = None
    steps: list[StepRecord] = Field(default_factory=list)
    replans: list[ReplanRecord] = Field(default_factory=list)
    attempts: int = 1
    verdict: Verdict | None = None
    verdicts: list[Verdict] = Field(default_factory=list, description="the validator's verdict per attempt")
    goal: GoalCheck | None = None
    final_facts: list[str] = Field(default_factory=list)
    side_effects: list[WorldChange] = Field(
        default_factory=list, description="world facts that changed and are not in the goal (doors left open, "
                                          "appliances left on, items moved or heated that the goal does not ask for)")
    storyboard_path: str | None = None
    storyboard_uri: str | None = None
    metrics: ExecutionMetrics = Field(default_factory=ExecutionMetrics)
    warnings: list[str] = Field(default_factory=list)
    message: str = Field(default="", description="a one-line summary (for the user on critical)")


def _positions(state: Any) -> dict[str, list[float]]:
    """Where the movable objects (blocks, items) are."""
    return {o.name: list(o.position) for o in state.objects if o.kind in ("block", "item")}


def _step_text(s: PlanStep | Any) -> str:
    return f"{s.action}({', '.join(map(str, s.args))})"


def _is_replan(rec: Any) -> bool:
    return (rec.result.message or "").startswith(REPLAN_MESSAGE)


def _plan_record(rt: Runtime, ws: str, *, reset: bool = True):
    """The plan to execute: the latest solved one. After a reset the world is in the model's initial
    state, so a plan an earlier execution re-planned from its own observed state is skipped."""
    plans = rt.store.plans(ws, limit=50)
    if not plans:
        raise NotFound(f"workspace {ws} has no plan", code="no_plan",
                       hint="solve the workspace first (solve), then execute its plan")
    rec = plans[0]
    if reset:
        rec = next((p for p in plans if not _is_replan(p)), rec)
    status = rec.status or rec.result.status
    if status != "solved":
        raise InvalidInput(f"the latest plan of workspace {ws} is not solved (status {status!r})", code="plan_not_solved",
                           hint="fix the model and solve again; only a solved plan can be executed",
                           details={"plan_id": rec.id, "status": status})
    return rec


def _check_args(world: str, seed: int, max_replans: int, max_attempts: int) -> None:
    if world not in WORLDS:
        raise InvalidInput(f"unknown world {world!r}", code="unknown_world", hint=f"worlds: {', '.join(WORLDS)}")
    if not isinstance(seed, int) or not 0 <= seed <= 2**31 - 1:
        raise InvalidInput(f"seed must be an integer in [0, 2^31-1], got {seed!r}")
    if not isinstance(max_replans, int) or not 0 <= max_replans <= MAX_REPLANS:
        raise InvalidInput(f"max_replans must be in [0, {MAX_REPLANS}], got {max_replans!r}")
    if not isinstance(max_attempts, int) or not 1 <= max_attempts <= MAX_ATTEMPTS:
        raise InvalidInput(f"max_attempts must be in [1, {MAX_ATTEMPTS}], got {max_attempts!r}")


class _Frames:
    """Storyboard frames (caption, PNG), rendered by the world process, capped."""

    def __init__(self, wm: WorldManager, world: str, enabled: bool, every: int = 1) -> None:
        self.wm, self.world, self.enabled, self.every = wm, world, enabled, max(1, every)
        self.frames: list[tuple[str, bytes]] = []
        self.warnings: list[str] = []

    def annotate(self, text: str) -> None:
        """Append ``text`` to the last frame's caption (the state it shows is the one meant)."""
        if self.frames:
            caption, png = self.frames[-1]
            self.frames[-1] = (caption + text, png)

    async def take(self, caption: str, *, key: bool = False) -> None:
        if not self.enabled or (len(self.frames) >= MAX_FRAMES and not key):
            return
        try:
            png = await anyio.to_thread.run_sync(lambda: self.wm.render_png(self.world, 320, 240))
        except WorldError:
            raise
        except TapasError as exc:  # pragma: no cover - a render failure must not fail the execution
            self.warnings.append(f"frame {caption!r} not rendered: {exc.code}")
            return
        if len(self.frames) >= MAX_FRAMES:
            self.frames[-1] = (caption, png)  # keep the last (key) frame
        else:
            self.frames.append((caption, png))


@dataclass(frozen=True)
class ExecutionRequest:
    """What to execute and how (the execute_plan tool's arguments; checked when it runs).

    ``use_llm``: None = the executor and validator use an LLM when one is configured, False =
    deterministic mapper and fact check only, True = require an LLM. ``reset``: reset the world to
    ``scenario``/``seed`` (``options``: the scenario's, e.g. the blocks) first; a plan recorded by an
    earlier execution's re-planning is then not the one started from."""

    workspace: str
    world: str
    scenario: str | None = None
    seed: int = 0
    reset: bool = True
    options: dict[str, Any] | None = None
    max_replans: int = 2
    max_attempts: int = 2
    storyboard: bool = True
    use_llm: bool | None = None
    max_turns: int = 6


async def execute_plan(rt: Runtime, request: ExecutionRequest, *, worlds: WorldManager | None = None,
                       progress: ProgressFn | None = None, services: LLMServices | None = None,
                       after_step: AfterStep | None = None) -> ExecutionResult:
    """Execute the workspace's latest solved plan as ``request`` says (see the module docstring) in
    ``worlds`` (default: the runtime's world manager), with the LLM ``services`` (default: the
    runtime's). ``after_step`` (tests, demos) is awaited after every step, e.g. to disturb the
    world. One execution per world at a time, in every runtime and replica over the store's database
    (the store's world lease): a second call while one runs answers ``busy`` (their skills would
    interleave in the same world). The workspace is leased while it runs: deleting it meanwhile
    answers ``busy``.
    """
    r = request
    _check_args(r.world, r.seed, r.max_replans, r.max_attempts)
    rt.store.get(r.workspace)  # NotFound for an unknown workspace
    plan_rec = _plan_record(rt, r.workspace, reset=r.reset)
    with rt.store.world_lease(r.world, "execute_plan"), rt.store.lease(r.workspace, "execute_plan"):
        run = _Execution(rt, r, plan_rec, worlds if worlds is not None else rt.worlds, services or rt.llm,
                         _Hooks(progress, after_step))
        return await run.run()


def _same_plan(a: list, b: list) -> bool:
    """Two instruction lists with the same actions and arguments in the same order."""
    def key(ins: Any) -> tuple:
        return (getattr(ins, "action", None), tuple(getattr(ins, "args", ()) or ()))

    return len(a) == len(b) and all(key(x) == key(y) for x, y in zip(a, b))


def _nothing_ran(verdict: Verdict, check: GoalCheck, steps: list[StepRecord], skills_run: int, world: str) -> Verdict:
    """No success when no skill ran, a step failed and the goal could not be checked from the facts
    (e.g. every step was ``unmappable_step``): nothing was done, so nothing was achieved. And no
    retry after an ``unmappable_step``: another attempt would meet the same action again."""
    last = steps[-1] if steps else None
    if verdict.verdict == "retry" and last is not None and last.error == "unmappable_step":
        return verdict.model_copy(update={
            "verdict": "critical",
            "feedback": (f"{last.step}: no skill of the {world} world performs this action (unmappable_step), so "
                         f"another attempt cannot reach the goal; {verdict.feedback}")})
    if verdict.verdict != "success" or skills_run or check.complete or all(s.status == "done" for s in steps):
        return verdict
    errors = sorted({s.error or "failed" for s in steps if s.status != "done"})
    return verdict.model_copy(update={
        "verdict": "critical", "overruled": verdict.source != "facts",
        "feedback": (f"no skill ran in the {world} world: every executed step failed ({', '.join(errors)}), so the "
                     "goal was not achieved by this execution"
                     + (f"; unverified goals: {', '.join(check.unverified)}" if check.unverified else "")
                     + " - map the plan's actions onto the world's skills (list_skills) or adapt the domain")})


@dataclass(frozen=True)
class _Hooks:
    """The caller's callbacks: progress messages, and a hook awaited after every step."""

    progress: ProgressFn | None = None
    after_step: AfterStep | None = None


@dataclass
class _Execution:
    """One execute_plan call inside its leases, phase by phase: :meth:`prepare` (LLM backends, the
    world reset, the goal, the translation), :meth:`run_steps` (an instruction list, re-planning on a
    failed step), :meth:`validate` and :meth:`retry` (the validator's rounds), :meth:`result`
    (status, storyboard, metrics)."""

    rt: Runtime
    req: ExecutionRequest
    plan_rec: Any
    wm: WorldManager
    llm: LLMServices
    hooks: _Hooks
    started: float = field(default_factory=time.perf_counter)
    meter: UsageMeter = field(default_factory=UsageMeter)
    backend: LLMBackend | None = None
    validator_backend: LLMBackend | None = None
    max_tokens: int | None = None
    steps: list[StepRecord] = field(default_factory=list)
    replans: list[ReplanRecord] = field(default_factory=list)
    verdicts: list[Verdict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    facts: list[str] = field(default_factory=list)
    instructions: list = field(default_factory=list)
    sim_steps: int = 0
    skill_wall: float = 0.0
    skills_run: int = 0
    skills_failed: int = 0
    n_plan: int = 0
    attempt: int = 1
    skills_run_at_plan: int = 0  # skills_run when the current instruction list started
    final_verdict: Verdict | None = None
    check: GoalCheck | None = None
    unsolvable_reason: str | None = None
    feedback: str | None = None
    # set by prepare()
    state: Any = field(init=False)  # the world's state at the start
    view: WorldView = field(init=False)
    reset_facts: list[str] | None = field(init=False)
    goal_atoms: Any = field(init=False)
    tr: Any = field(init=False)  # the translation of the first plan
    executor: ActionExecutor = field(init=False)
    validator: Validator = field(init=False)
    frames: _Frames = field(init=False)

    async def say(self, msg: str) -> None:
        log.info("execute_plan[%s]: %s", self.req.workspace, msg)
        if self.hooks.progress is not None:
            try:
                await self.hooks.progress(msg)
            except Exception:  # progress must never fail the work
                log.debug("progress callback failed", exc_info=True)

    # ---- prepare: LLM backends (per-call meter), world, goal, translation ----
    def _backends(self) -> None:
        if self.req.use_llm is False:
            return
        if self.req.use_llm is True:
            self.llm.require()
        if self.llm.configured:
            self.backend = MeteredBackend(self.llm.backend("executor"), self.meter, agent="executor")
            self.validator_backend = MeteredBackend(self.llm.backend("validator"), self.meter, agent="validator")
            self.max_tokens = getattr(self.llm.options, "max_tokens", None)

    async def prepare(self) -> None:
        r, wm = self.req, self.wm
        self._backends()
        skills, _scenarios = await anyio.to_thread.run_sync(lambda: wm.list_skills(r.world))
        if r.reset:
            self.state, _ = await anyio.to_thread.run_sync(lambda: wm.reset(r.world, r.scenario, r.seed, options=r.options))
        else:
            self.state, _ = await anyio.to_thread.run_sync(lambda: wm.state(r.world))
        self.view = WorldView.of(r.world, skills, self.state)
        # the world in the state the model's initial state describes (for predicates matched by extension)
        self.reset_facts = list(self.state.facts) if r.reset else None
        self.goal_atoms = await replan_ops.model_goal_atoms(self.rt, r.workspace)
        await self.say(f"translating plan {self.plan_rec.id}")
        self.tr = await translate_ops.translate_plan(self.rt, r.workspace, plan_id=self.plan_rec.id, use_llm=r.use_llm)
        self.instructions = list(self.tr.instructions)
        self.warnings = [f"translation: {w}" for w in (self.tr.warnings or [])]
        self.executor = ActionExecutor(self.view, self.run_skill, backend=self.backend, max_turns=r.max_turns,
                                       max_tokens=self.max_tokens, workspace=r.workspace)
        self.validator = Validator(self.validator_backend, max_tokens=self.max_tokens, workspace=r.workspace)
        self.facts = list(self.state.facts)
        n = len(self.instructions)
        self.frames = _Frames(wm, r.world, r.storyboard, max(1, math.ceil(n / (MAX_FRAMES - 3))) if n else 1)

    async def run_skill(self, skill: str, args: dict[str, Any]) -> SkillResult:
        world = self.req.world
        res, _ = await anyio.to_thread.run_sync(lambda: self.wm.execute(world, skill, args))
        if res.observation.startswith("(the world was restarted"):  # its state was lost: do not go on blindly
            raise WorldError(f"the {world} world was restarted after a crash; its state was reset",
                             code="world_crashed", hint="execute the plan again (the world is reset first)")
        self.skills_run += 1
        self.skills_failed += 0 if res.success else 1
        self.sim_steps += res.metrics.sim_steps
        self.skill_wall += res.metrics.wall_s
        if res.facts:
            self.facts = list(res.facts)
        return res

    def crash(self, exc: WorldError) -> WorldError:
        done = [f"{s.step}: {s.status}" for s in self.steps]
        return WorldError(f"the {self.req.world} world failed during execution: {exc.message}", code=exc.code,
                          hint=exc.hint or "the next call restarts the world (its state is lost)",
                          details={"workspace": self.req.workspace, "executed": done[-50:],
                                   "steps_executed": len(self.steps), "replans": len(self.replans),
                                   "skills_run": self.skills_run})

    async def replan(self, trigger: str, reason: str, after: str | None) -> list | None:
        """A new instruction list from the observed facts, or None (recorded in ``replans``)."""
        ws = self.req.workspace
        await self.say(f"re-planning from the observed state ({reason[:120]})")
        rp = await replan_ops.replan_from_facts(self.rt, ws, list(self.facts), world=self.req.world,
                                                reset_facts=self.reset_facts, kinds=self.view.kinds)
        self.n_plan += 1
        self.replans.append(ReplanRecord(
            number=len(self.replans) + 1, trigger=trigger, after_step=after, reason=reason[:500], status=rp.status,
            plan_id=rp.plan_id, steps=[_step_text(s) for s in rp.steps],
            dropped_facts=list(rp.dropped_facts or [])[:50], detail=rp.reason))
        if rp.status != "solved":
            return None
        if rp.plan_id is not None:
            t2 = await translate_ops.translate_plan(self.rt, ws, plan_id=rp.plan_id, use_llm=self.req.use_llm)
            self.warnings.extend(f"translation (plan {rp.plan_id}): {w}" for w in (t2.warnings or []))
            return list(t2.instructions)
        return template_instructions(rp.steps)

    def tag(self) -> str:
        return f"re-plan {self.n_plan}: " if self.n_plan else ""

    # ---- run: the instruction lists (re-planning on a failed step), then the validator's rounds ----
    async def run(self) -> ExecutionResult:
        await self.prepare()
        try:
            await self.frames.take("start", key=True)
            while True:
                await self.run_steps()
                if not await self.retry(await self.validate()):
                    break
            await self.frames.take(f"end: {self.final_verdict.verdict if self.final_verdict else 'stopped'}", key=True)
            end_state, _ = await anyio.to_thread.run_sync(lambda: self.wm.state(self.req.world))
        except WorldError as exc:
            if exc.code in ("world_crashed", "world_timeout"):
                raise self.crash(exc) from None
            raise
        return self.result(end_state)

    async def run_steps(self) -> None:
        """The current instruction list, step by step; a failed step re-plans from the observed facts."""
        i = 0
        while i < len(self.instructions):
            if len(self.steps) >= MAX_STEPS_RUN:
                self.warnings.append(f"stopped after {MAX_STEPS_RUN} executed steps")
                return
            rec = await self._step(i)
            if rec.status == "done":
                i += 1
            elif await self._replan_after(i, rec):
                i = 0
            else:
                return

    async def _step(self, i: int) -> StepRecord:
        ins, n = self.instructions[i], len(self.instructions)
        await self.say(f"step {i + 1}/{n}" + (f" (plan {self.n_plan})" if self.n_plan else "") + f": {ins.text}")
        rec = await self.executor.execute_step(i, ins.action, list(ins.args), ins.text, list(self.facts),
                                               feedback=self.feedback, plan=self.n_plan, attempt=self.attempt,
                                               internal=list(ins.omitted))
        self.steps.append(rec)
        if self.hooks.after_step is not None:
            await self.hooks.after_step(rec)
            self.facts = await anyio.to_thread.run_sync(lambda: self.wm.facts(self.req.world))
        if rec.status == "done":
            await self.say(f"step {i + 1}/{n} done: {rec.summary[:120]}")
            if (i + 1) % self.frames.every == 0 or i + 1 == n:
                await self.frames.take(f"{self.tag()}{i + 1}. {rec.step}")
        else:
            await self.say(f"step {i + 1}/{n} failed: {rec.error}: {(rec.reason or '')[:160]}")
            await self.frames.take(f"{self.tag()}{i + 1}. FAILED {rec.step} ({rec.error})", key=True)
        return rec

    async def _replan_after(self, i: int, rec: StepRecord) -> bool:
        """Re-plan after the failed step ``i``; True when a new instruction list replaces the current one."""
        if len(self.replans) >= self.req.max_replans:
            return False
        if rec.error == "unmappable_step":  # a re-plan from the same facts gives the same actions
            self.warnings.append(f"no re-planning after {rec.step}: no skill of the {self.req.world} world performs "
                                 "it (unmappable_step); re-planning cannot change the model's actions")
            return False
        ran_before = self.skills_run_at_plan
        new = await self.replan("step_failed", f"{rec.step} failed: {rec.error}: {rec.reason or ''}", rec.step)
        if new is None:
            if self.replans[-1].status == "unsolvable":
                self.unsolvable_reason = self.replans[-1].detail or "no plan reaches the goal from the observed state"
            return False
        if _same_plan(new, self.instructions[i:]) and self.skills_run == ran_before:
            self.replans[-1].detail = "the same plan as the one that just failed, and nothing changed: not run again"
            return False
        self.instructions = new
        self.skills_run_at_plan = self.skills_run
        await self.say(f"new plan with {len(new)} step(s)")
        return True

    async def validate(self) -> Verdict:
        """The goal checked against the facts (read again: the world is the truth), then the validator."""
        world, g = self.req.world, self.goal_atoms
        self.facts = await anyio.to_thread.run_sync(lambda: self.wm.facts(world))
        check = check_goal(self.view, self.facts, g.atoms, g.negative, g.unmapped, normalise=replan_ops.world_atom,
                           predicates=g.predicates, spelling=g.spelling, reset_facts=self.reset_facts)
        await self.say("validator: reviewing the log and the final facts")
        verdict = await self.validator.review(check, self.facts, self.steps,
                                              can_retry=self.attempt < self.req.max_attempts)
        verdict = _nothing_ran(verdict, check, self.steps, self.skills_run, world)  # facts only, before the LLM's judgement
        self.check = check.judged(verdict)
        if self.unsolvable_reason and verdict.verdict == "retry":
            verdict = verdict.model_copy(update={
                "verdict": "critical",
                "feedback": f"the goal cannot be reached from the observed state ({self.unsolvable_reason}); "
                            f"{verdict.feedback}"})
        self.verdicts.append(verdict)
        self.final_verdict = verdict
        return verdict

    async def retry(self, verdict: Verdict) -> bool:
        """On the validator's ``retry`` (within the limits), re-plan: True when another attempt runs."""
        r = self.req
        if verdict.verdict != "retry" or self.attempt >= r.max_attempts or len(self.replans) >= r.max_replans:
            return False
        assert self.check is not None
        self.frames.annotate(f" -> validator: retry ({', '.join(self.check.missing)[:60]})")
        new = await self.replan("validator_retry", verdict.feedback, None)
        if new is None:
            if self.replans[-1].status == "unsolvable":
                self.final_verdict = verdict.model_copy(update={
                    "verdict": "critical",
                    "feedback": f"the goal cannot be reached from the observed state; {verdict.feedback}"})
                self.verdicts[-1] = self.final_verdict
            return False
        if not new:  # the model thinks the goal holds: the world disagrees, no plan can help
            self.warnings.append("re-planning found the goal already true in the model while the facts deny it "
                                 "(the model and the world disagree)")
            return False
        if _same_plan(new, self.instructions) and self.skills_run == self.skills_run_at_plan:
            self.replans[-1].detail = "the same plan as the one just executed, and no skill ran: not run again"
            return False
        self.skills_run_at_plan = self.skills_run
        self.attempt += 1
        self.feedback = verdict.feedback
        self.instructions = new
        await self.say(f"attempt {self.attempt}: executing a new plan with {len(new)} step(s)")
        return True

    # ---- result: status, side effects, storyboard, metrics ----
    def result(self, end_state: Any) -> ExecutionResult:
        r, check, verdict, state = self.req, self.check, self.final_verdict, self.state
        assert check is not None and verdict is not None
        changes = side_effects(state.facts, end_state.facts, check, normalise=replan_ops.world_atom,
                               start_positions=_positions(state), end_positions=_positions(end_state))
        if verdict.verdict == "success":  # never on goals the world did not observe alone
            status = "partial" if verdict.unverified or not check.observed else "success"
        else:
            status = "critical" if verdict.verdict == "critical" else "failed"
        sb_path, sb_uri = self._storyboard(status)
        return ExecutionResult(
            workspace=r.workspace, world=r.world, scenario=state.scenario, seed=state.seed, status=status,
            plan_id=self.plan_rec.id, mapper="llm" if self.backend is not None else "deterministic",
            translation_source=getattr(self.tr, "source", None), steps=self.steps, replans=self.replans,
            attempts=self.attempt, verdict=verdict, verdicts=self.verdicts, goal=check, final_facts=list(self.facts),
            side_effects=changes, storyboard_path=sb_path, storyboard_uri=sb_uri, metrics=self._metrics(),
            warnings=self.warnings, message=self._message(status, verdict, changes),
        )

    def _storyboard(self, status: str) -> tuple[str | None, str | None]:
        """The frames composed into one PNG, saved in the workspace (path, resource URI); a failure is a warning."""
        ws = self.req.workspace
        self.warnings.extend(self.frames.warnings)
        if not (self.req.storyboard and self.frames.frames):
            return None, None
        try:
            png = storyboard.compose_storyboard(
                self.frames.frames, columns=4,
                title=f"execute_plan {ws}: {self.req.world}/{self.state.scenario} seed {self.state.seed} - {status}")
            path = storyboard.save_storyboard(self.rt, ws, png)
        except (TapasError, OSError, ValueError) as exc:
            self.warnings.append(f"storyboard not saved: {type(exc).__name__}: {exc}")
            return None, None
        return str(path), f"tapas://workspaces/{ws}/storyboard.png"

    def _message(self, status: str, verdict: Verdict, changes: list[WorldChange]) -> str:
        world, steps, replans = self.req.world, len(self.steps), len(self.replans)
        message = {
            "success": f"goal reached in the {world} world ({steps} step(s), {replans} re-planning(s))",
            "partial": ("the checkable goal atoms hold; unverified: " + ", ".join(verdict.unverified)
                        if verdict.unverified else "no goal atom is observable in the world; the LLM validator "
                        "judged them all"),
            "failed": f"goal not reached: {verdict.feedback}",
            "critical": f"critical failure, the user must act: {verdict.feedback}",
        }[status]
        if changes:
            message += "; side effects: " + "; ".join(c.text for c in changes[:6]) + (" ..." if len(changes) > 6 else "")
        return message

    def _metrics(self) -> ExecutionMetrics:
        usage, steps = self.meter.snapshot(), self.steps
        wall = round(time.perf_counter() - self.started, 3)
        grounded: dict[str, int] = {}
        for s in steps:
            grounded[s.grounded_by] = grounded.get(s.grounded_by, 0) + 1
        tr_usage = getattr(self.tr, "usage", None)
        return ExecutionMetrics(
            steps_run=len(steps), grounded_by=grounded,
            llm_calls_per_step=round(usage.calls / len(steps), 3) if steps else float(usage.calls),
            s_per_step=round(wall / len(steps), 3) if steps else 0.0,
            skills_run=self.skills_run, skills_failed=self.skills_failed, sim_steps=self.sim_steps,
            skill_wall_s=round(self.skill_wall, 4),
            sim_steps_per_s=round(self.sim_steps / self.skill_wall, 1) if self.skill_wall > 0 else 0.0,
            wall_s=wall, frames=len(self.frames.frames), llm_usage=usage,
            translation_usage=tr_usage if isinstance(tr_usage, UsageSnapshot) else None,
        )
