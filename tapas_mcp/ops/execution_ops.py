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
from dataclasses import dataclass
from typing import Any, Literal

import anyio
from pydantic import Field

from tapas_mcp.agents.execution import ActionExecutor, StepRecord, WorldView
from tapas_mcp.agents.validator import GoalCheck, Validator, Verdict, WorldChange, check_goal, side_effects
from tapas_mcp.errors import InvalidInput, NotFound, TapasError
from tapas_mcp.llm import LLMBackend, MeteredBackend, UsageMeter, UsageSnapshot
from tapas_mcp.ops.models import _Out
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
    from tapas_mcp.ops.replan import REPLAN_MESSAGE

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
    world_manager = worlds if worlds is not None else rt.worlds
    workspace, world, seed, reset = r.workspace, r.world, r.seed, r.reset
    _check_args(world, seed, r.max_replans, r.max_attempts)
    rt.store.get(workspace)  # NotFound for an unknown workspace
    plan_rec = _plan_record(rt, workspace, reset=reset)
    with rt.store.world_lease(world, "execute_plan"), rt.store.lease(workspace, "execute_plan"):
        return await _execute(rt, world_manager, workspace, world, plan_rec, scenario=r.scenario, seed=seed,
                              reset=reset, options=r.options, max_replans=r.max_replans,
                              max_attempts=r.max_attempts, storyboard=r.storyboard, use_llm=r.use_llm,
                              progress=progress, services=services, max_turns=r.max_turns, after_step=after_step)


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


async def _execute(rt: Runtime, wm: WorldManager, workspace: str, world: str, plan_rec: Any, *, scenario: str | None,
                   seed: int, reset: bool, options: dict[str, Any] | None, max_replans: int, max_attempts: int,
                   storyboard: bool, use_llm: bool | None, progress: ProgressFn | None, services: Any,
                   max_turns: int, after_step: AfterStep | None) -> ExecutionResult:
    from tapas_mcp.ops import replan as replan_ops
    from tapas_mcp.ops import translate_ops

    started = time.perf_counter()

    async def say(msg: str) -> None:
        log.info("execute_plan[%s]: %s", workspace, msg)
        if progress is not None:
            try:
                await progress(msg)
            except Exception:  # progress must never fail the work
                log.debug("progress callback failed", exc_info=True)

    # ---- LLM backends (per-call meter) ----
    backend: LLMBackend | None = None
    validator_backend: LLMBackend | None = None
    call_meter = UsageMeter()
    max_tokens = None
    if use_llm is not False:
        svc = services or rt.llm
        if use_llm is True:
            svc.require()
        if svc.configured:
            backend = MeteredBackend(svc.backend("executor"), call_meter, agent="executor")
            validator_backend = MeteredBackend(svc.backend("validator"), call_meter, agent="validator")
            max_tokens = getattr(svc.options, "max_tokens", None)

    # ---- world, goal, translation ----
    skills, _scenarios = await anyio.to_thread.run_sync(lambda: wm.list_skills(world))
    if reset:
        state, _ = await anyio.to_thread.run_sync(lambda: wm.reset(world, scenario, seed, options=options))
    else:
        state, _ = await anyio.to_thread.run_sync(lambda: wm.state(world))
    view = WorldView.of(world, skills, state)
    # the world in the state the model's initial state describes (for predicates matched by extension)
    reset_facts = list(state.facts) if reset else None
    goal_atoms = await replan_ops.model_goal_atoms(rt, workspace)
    await say(f"translating plan {plan_rec.id}")
    tr = await translate_ops.translate_plan(rt, workspace, plan_id=plan_rec.id, use_llm=use_llm)
    instructions = list(tr.instructions)
    warnings: list[str] = [f"translation: {w}" for w in (tr.warnings or [])]

    executor = ActionExecutor(view, None, backend=backend, max_turns=max_turns, max_tokens=max_tokens,  # type: ignore[arg-type]
                              workspace=workspace)
    validator = Validator(validator_backend, max_tokens=max_tokens, workspace=workspace)
    steps: list[StepRecord] = []
    replans: list[ReplanRecord] = []
    verdicts: list[Verdict] = []
    facts: list[str] = list(state.facts)
    sim_steps = 0
    skill_wall = 0.0
    skills_run = skills_failed = 0
    n_plan = 0
    attempt = 1
    skills_run_at_plan = 0  # skills_run when the current instruction list started

    async def run_skill(skill: str, args: dict[str, Any]) -> SkillResult:
        nonlocal sim_steps, skill_wall, skills_run, skills_failed, facts
        res, _ = await anyio.to_thread.run_sync(lambda: wm.execute(world, skill, args))
        if res.observation.startswith("(the world was restarted"):  # its state was lost: do not go on blindly
            raise WorldError(f"the {world} world was restarted after a crash; its state was reset",
                             code="world_crashed", hint="execute the plan again (the world is reset first)")
        skills_run += 1
        skills_failed += 0 if res.success else 1
        sim_steps += res.metrics.sim_steps
        skill_wall += res.metrics.wall_s
        if res.facts:
            facts = list(res.facts)
        return res

    executor.run_skill = run_skill
    every = max(1, math.ceil(len(instructions) / (MAX_FRAMES - 3))) if instructions else 1
    frames = _Frames(wm, world, storyboard, every)

    def crash(exc: WorldError) -> WorldError:
        done = [f"{s.step}: {s.status}" for s in steps]
        return WorldError(f"the {world} world failed during execution: {exc.message}", code=exc.code,
                          hint=exc.hint or "the next call restarts the world (its state is lost)",
                          details={"workspace": workspace, "executed": done[-50:], "steps_executed": len(steps),
                                   "replans": len(replans), "skills_run": skills_run})

    async def replan(trigger: str, reason: str, after: str | None) -> list | None:
        """A new instruction list from the observed facts, or None (recorded in ``replans``)."""
        nonlocal n_plan
        await say(f"re-planning from the observed state ({reason[:120]})")
        rp = await replan_ops.replan_from_facts(rt, workspace, list(facts), world=world, reset_facts=reset_facts,
                                                kinds=view.kinds)
        n_plan += 1
        rec = ReplanRecord(number=len(replans) + 1, trigger=trigger, after_step=after, reason=reason[:500],
                           status=rp.status, plan_id=rp.plan_id, steps=[_step_text(s) for s in rp.steps],
                           dropped_facts=list(rp.dropped_facts or [])[:50], detail=rp.reason)
        replans.append(rec)
        if rp.status != "solved":
            return None
        if rp.plan_id is not None:
            t2 = await translate_ops.translate_plan(rt, workspace, plan_id=rp.plan_id, use_llm=use_llm)
            warnings.extend(f"translation (plan {rp.plan_id}): {w}" for w in (t2.warnings or []))
            return list(t2.instructions)
        from tapas_mcp.agents.translator import template_instructions

        return template_instructions(rp.steps)

    def tag() -> str:
        return f"re-plan {n_plan}: " if n_plan else ""

    final_verdict: Verdict | None = None
    check: GoalCheck | None = None
    unsolvable_reason: str | None = None
    feedback: str | None = None
    try:
        await frames.take("start", key=True)
        while True:
            # ---- execute the current instruction list (re-planning on a failed step) ----
            i = 0
            while i < len(instructions):
                if len(steps) >= MAX_STEPS_RUN:
                    warnings.append(f"stopped after {MAX_STEPS_RUN} executed steps")
                    break
                ins = instructions[i]
                await say(f"step {i + 1}/{len(instructions)}" + (f" (plan {n_plan})" if n_plan else "")
                          + f": {ins.text}")
                rec = await executor.execute_step(i, ins.action, list(ins.args), ins.text, list(facts),
                                                  feedback=feedback, plan=n_plan, attempt=attempt,
                                                  internal=list(ins.omitted))
                steps.append(rec)
                if after_step is not None:
                    await after_step(rec)
                    facts = await anyio.to_thread.run_sync(lambda: wm.facts(world))
                if rec.status == "done":
                    await say(f"step {i + 1}/{len(instructions)} done: {rec.summary[:120]}")
                    if (i + 1) % frames.every == 0 or i + 1 == len(instructions):
                        await frames.take(f"{tag()}{i + 1}. {rec.step}")
                    i += 1
                    continue
                await say(f"step {i + 1}/{len(instructions)} failed: {rec.error}: {(rec.reason or '')[:160]}")
                await frames.take(f"{tag()}{i + 1}. FAILED {rec.step} ({rec.error})", key=True)
                if len(replans) >= max_replans:
                    break
                if rec.error == "unmappable_step":  # a re-plan from the same facts gives the same actions
                    warnings.append(f"no re-planning after {rec.step}: no skill of the {world} world performs it "
                                    "(unmappable_step); re-planning cannot change the model's actions")
                    break
                ran_before = skills_run_at_plan
                new = await replan("step_failed", f"{rec.step} failed: {rec.error}: {rec.reason or ''}", rec.step)
                if new is None:
                    if replans[-1].status == "unsolvable":
                        unsolvable_reason = replans[-1].detail or "no plan reaches the goal from the observed state"
                    break
                if _same_plan(new, instructions[i:]) and skills_run == ran_before:
                    replans[-1].detail = "the same plan as the one that just failed, and nothing changed: not run again"
                    break
                instructions, i = new, 0
                skills_run_at_plan = skills_run
                await say(f"new plan with {len(new)} step(s)")
            # ---- validate (facts read again: the world is the truth) ----
            facts = await anyio.to_thread.run_sync(lambda: wm.facts(world))
            check = check_goal(view, facts, goal_atoms.atoms, goal_atoms.negative, goal_atoms.unmapped,
                               normalise=replan_ops.world_atom, predicates=goal_atoms.predicates,
                               spelling=goal_atoms.spelling, reset_facts=reset_facts)
            await say("validator: reviewing the log and the final facts")
            verdict = await validator.review(check, facts, steps, can_retry=attempt < max_attempts)
            verdict = _nothing_ran(verdict, check, steps, skills_run, world)  # facts only, before the LLM's judgement
            check = check.judged(verdict)
            if unsolvable_reason and verdict.verdict == "retry":
                verdict = verdict.model_copy(update={
                    "verdict": "critical",
                    "feedback": f"the goal cannot be reached from the observed state ({unsolvable_reason}); "
                                f"{verdict.feedback}"})
            verdicts.append(verdict)
            final_verdict = verdict
            if verdict.verdict != "retry" or attempt >= max_attempts or len(replans) >= max_replans:
                break
            frames.annotate(f" -> validator: retry ({', '.join(check.missing)[:60]})")
            new = await replan("validator_retry", verdict.feedback, None)
            if new is None:
                if replans[-1].status == "unsolvable":
                    final_verdict = verdict.model_copy(update={
                        "verdict": "critical",
                        "feedback": f"the goal cannot be reached from the observed state; {verdict.feedback}"})
                    verdicts[-1] = final_verdict
                break
            if not new:  # the model thinks the goal holds: the world disagrees, no plan can help
                warnings.append("re-planning found the goal already true in the model while the facts deny it "
                                "(the model and the world disagree)")
                break
            if _same_plan(new, instructions) and skills_run == skills_run_at_plan:
                replans[-1].detail = "the same plan as the one just executed, and no skill ran: not run again"
                break
            skills_run_at_plan = skills_run
            attempt += 1
            feedback = verdict.feedback
            instructions = new
            await say(f"attempt {attempt}: executing a new plan with {len(new)} step(s)")
        await frames.take(f"end: {final_verdict.verdict if final_verdict else 'stopped'}", key=True)
        end_state, _ = await anyio.to_thread.run_sync(lambda: wm.state(world))
    except WorldError as exc:
        if exc.code in ("world_crashed", "world_timeout"):
            raise crash(exc) from None
        raise

    assert check is not None and final_verdict is not None
    changes = side_effects(state.facts, end_state.facts, check, normalise=replan_ops.world_atom,
                           start_positions=_positions(state), end_positions=_positions(end_state))
    if final_verdict.verdict == "success":  # never on goals the world did not observe alone
        status = "partial" if final_verdict.unverified or not check.observed else "success"
    elif final_verdict.verdict == "critical":
        status = "critical"
    else:
        status = "failed"

    sb_path = sb_uri = None
    warnings.extend(frames.warnings)
    if storyboard and frames.frames:
        try:
            from tapas_mcp.ops import storyboard as sb

            png = sb.compose_storyboard(frames.frames, columns=4,
                                        title=f"execute_plan {workspace}: {world}/{state.scenario} seed {state.seed}"
                                              f" - {status}")
            path = sb.save_storyboard(rt, workspace, png)
            sb_path = str(path)
            sb_uri = f"tapas://workspaces/{workspace}/storyboard.png"
        except (ImportError, TapasError, OSError, ValueError) as exc:
            warnings.append(f"storyboard not saved: {type(exc).__name__}: {exc}")

    message = {
        "success": f"goal reached in the {world} world ({len(steps)} step(s), {len(replans)} re-planning(s))",
        "partial": ("the checkable goal atoms hold; unverified: " + ", ".join(final_verdict.unverified)
                    if final_verdict.unverified else "no goal atom is observable in the world; the LLM validator "
                    "judged them all"),
        "failed": f"goal not reached: {final_verdict.feedback}",
        "critical": f"critical failure, the user must act: {final_verdict.feedback}",
    }[status]
    if changes:
        message += "; side effects: " + "; ".join(c.text for c in changes[:6]) + (" ..." if len(changes) > 6 else "")
    usage = call_meter.snapshot()
    wall = round(time.perf_counter() - started, 3)
    grounded: dict[str, int] = {}
    for s in steps:
        grounded[s.grounded_by] = grounded.get(s.grounded_by, 0) + 1
    metrics = ExecutionMetrics(
        steps_run=len(steps), grounded_by=grounded,
        llm_calls_per_step=round(usage.calls / len(steps), 3) if steps else float(usage.calls),
        s_per_step=round(wall / len(steps), 3) if steps else 0.0,
        skills_run=skills_run, skills_failed=skills_failed, sim_steps=sim_steps, skill_wall_s=round(skill_wall, 4),
        sim_steps_per_s=round(sim_steps / skill_wall, 1) if skill_wall > 0 else 0.0,
        wall_s=wall, frames=len(frames.frames), llm_usage=usage,
        translation_usage=getattr(tr, "usage", None) if isinstance(getattr(tr, "usage", None), UsageSnapshot) else None,
    )
    return ExecutionResult(
        workspace=workspace, world=world, scenario=state.scenario, seed=state.seed, status=status,
        plan_id=plan_rec.id, mapper="llm" if backend is not None else "deterministic",
        translation_source=getattr(tr, "source", None), steps=steps, replans=replans, attempts=attempt,
        verdict=final_verdict, verdicts=verdicts, goal=check, final_facts=list(facts), side_effects=changes,
        storyboard_path=sb_path,
        storyboard_uri=sb_uri, metrics=metrics, warnings=warnings, message=message,
    )
