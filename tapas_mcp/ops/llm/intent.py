"""The plan-intent loop of a call (paper §IV-B): simulate the plan, check it against the user's
text, send a violation back to the Goal Generator and solve again, bounded by the recursion limit.
Its state goes into the step's journal before each revision, so that a revision that must ask the
user resumes here (see :mod:`tapas_mcp.ops.llm.call`)."""

from __future__ import annotations

from typing import Any, Protocol

from tapas_mcp.agents.intent import IntentCheck, IntentChecker, IntentRound, IntentVerdict, evidence, revision
from tapas_mcp.agents.translator import action_signatures, template_instructions
from tapas_mcp.llm import LLMError
from tapas_mcp.results import Stage

__all__ = ["IntentLoop", "IntentHost", "INTENT_KEY"]

#: the step journal's entry of a plan-intent check whose goal revision is suspended
INTENT_KEY = "intent_check"


class IntentHost(Protocol):
    """What the loop needs of its call (:class:`tapas_mcp.ops.llm.call.Call`)."""

    rt: Any
    ws: str
    session: Any  # agents.session.AgentSession
    memory: Any  # agents.session.AgentMemory
    solved: Any  # ops.planning_ops.SolveOutcome
    intent: IntentCheck | None

    async def solve(self) -> Any: ...


class IntentLoop:
    """The plan-intent check of one call (its session, its solved plan, its solve); sets
    ``call.intent`` and, after revisions, ``call.solved``."""

    def __init__(self, call: IntentHost) -> None:
        self.call = call

    async def run(self) -> None:
        """The plan against the user's text: simulate, check; a violation goes back to the Goal
        Generator and the task is solved again, bounded by the recursion limit (each revision
        counts as one agent-to-agent request).

        Before each revision the check's state (counts, history, the verdicts that caused the
        revisions) is written to the step's journal: when the Goal Generator's revision must ask
        the user, the resumed step replays the revisions (their generations are in the journal, the
        suspended one continues its conversation) instead of solving and checking again."""
        c, s = self.call, self.call.session
        saved = s.journal.get(INTENT_KEY)
        check = IntentCheck.model_validate(saved["check"]) if saved else IntentCheck(verdict="not_run")
        verdicts = [IntentVerdict.model_validate(v) for v in saved["verdicts"]] if saved else []
        c.intent = check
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
        c = self.call
        s, opts = c.session, c.session.options
        res = c.solved.result
        if res.status != "solved" or not (res.validation and res.validation.valid):
            check.note = f"no valid plan to check (solve: {res.status})"
            if check.rounds:
                check.verdict = "violated"
            return None
        latest = c.rt.store.latest_build(c.ws)
        summary = latest.build.get("summary") if latest is not None else None
        await s.progress(f"intent checker: simulating the plan ({len(res.plan)} steps) and checking it")
        sim = await s.workspace.simulate(res.plan)
        try:
            verdict = await checker.check(
                descriptions={st.value: c.memory.descriptions.get(st.value, "") for st in Stage},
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
        c, s = self.call, self.call.session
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
            if c.solved is None:  # resumed: the plan of the last committed goal
                c.solved = await c.solve()
            return False
        if solve:
            c.solved = await c.solve()
        return True

