"""The Action Executor agent (paper §IV-C): one translated plan step at a time, as a sub-goal.

A generated domain's actions need not match the robot's skills (``put_block_onto(x, y)``,
``move(b, from, to)``, ``unstack(a, b)`` against ``pick`` / ``place``), so every step is grounded
anew against the skill library and the world's current facts. Deterministic first: the mapper
(:mod:`tapas_mcp.agents.execution.mapper`) grounds every step it can ground unambiguously (no LLM
call); the LLM is asked only when its grounding would be a guess (``StepPlan.ambiguous``: arguments
that name nothing in the world, objects or intent read from the text only, a choice the state does
not settle) or when a mapped skill fails and the mapper's repairs do not fix it.
``StepRecord.grounded_by`` says which path did it (:data:`GROUNDED_BY`).

* with an LLM, ReAct style: the model sees the skill library (names, typed parameters,
  descriptions), the instruction (text and plan step), the facts and earlier observations; it
  reasons, calls ``run_skill(skill, args)`` (the observation is the skill's result: success, text,
  error code, facts delta), and ends the step with ``step_done(summary)`` or ``step_failed(reason)``;
* without one, :class:`DeterministicMapper` (its module says how it grounds and repairs):
  execution therefore works with no LLM at all.

The agent does not know the world process: it gets a :class:`WorldView` (world name, skills,
objects and their kinds) and an async ``run_skill(skill, args) -> SkillResult`` from the caller.
Every step is recorded (:class:`StepRecord`): instruction, thoughts, skill calls with results,
status and, on failure, a stable error code.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, field_validator

from tapas_mcp.agents.execution.mapper import DeterministicMapper, StepPlan
from tapas_mcp.agents.execution.records import RunSkill, SkillCall, StepRecord
from tapas_mcp.agents.execution.view import WorldView
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import CONTINUE, AgentLLM, Tool, Toolbox, ToolResult, Transcript, converse
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMBackend, Message
from tapas_mcp.world.models import SkillResult

__all__ = ["ActionExecutor", "RunSkillArgs", "StepDone", "StepFailed"]

log = logging.getLogger("tapas_mcp.agents.execution")

class RunSkillArgs(BaseModel):
    """Run one skill of the robot in the world; returns the observation (success, what happened, an
    error code when it failed, facts that changed)."""

    skill: str = Field(description="a skill name from the library")
    args: Annotated[dict[str, Any] | list[Any], WithJsonSchema({  # a list: by position (mapped in the handler)
        "type": "object", "description": 'arguments by parameter name, e.g. {"block": "red"}'})] = Field(
        default_factory=dict)

    @field_validator("args", mode="before")
    @classmethod
    def _json_text(cls, v: Any) -> Any:  # some models send the arguments object as JSON text
        if isinstance(v, str):
            v = json.loads(v) if v.strip() else None
        return v or {}


class StepDone(BaseModel):
    """The instruction is carried out: end this step."""

    model_config = ConfigDict(json_schema_extra={"required": ["summary"]})  # asked for; a call without it still ends
    summary: str = ""


class StepFailed(BaseModel):
    """The instruction cannot be carried out with the available skills: end this step as failed."""

    model_config = ConfigDict(json_schema_extra={"required": ["reason"]})
    reason: str = ""


def _observation(res: SkillResult) -> str:
    data = {"success": res.success, "observation": res.observation, "error": res.error, "hint": res.hint,
            "added": res.added, "removed": res.removed,
            "side_effects": [s.object for s in res.side_effects], "facts": res.facts}
    return json.dumps({k: v for k, v in data.items() if v not in (None, [], "")})


class ActionExecutor:
    """Executes translated plan steps in one world (agent name ``executor``)."""

    agent = "executor"

    def __init__(self, view: WorldView, run_skill: RunSkill, *, backend: LLMBackend | None = None,
                 max_turns: int = 6, max_tokens: int | None = None, workspace: str | None = None) -> None:
        self.view = view
        self.run_skill = run_skill
        self.max_turns = max(1, int(max_turns))
        self.llm = AgentLLM(backend, self.agent, workspace, max_tokens) if backend is not None else None
        self.mapper = DeterministicMapper(view)
        self.observations: list[str] = []  # short history across steps (latest last)
        self._last_facts: list[str] = []

    async def execute_step(self, index: int, action: str, args: list[str], text: str, facts: list[str], *,
                           feedback: str | None = None, plan: int = 0, attempt: int = 1,
                           internal: Iterable[str] = ()) -> StepRecord:
        """Run one instruction. Deterministic first: the mapper grounds the step; the LLM (ReAct) is
        asked only when the grounding is a guess (``StepPlan.ambiguous``) or a skill of the mapped
        sequence fails (after the mapper's bounded repairs). ``internal``: arguments the translation
        marked as internal (heights, counters), which need not name a world object."""
        step = f"{action}({', '.join(map(str, args))})"
        rec = StepRecord(index=index, plan=plan, attempt=attempt, instruction=text, step=step)
        mapped = self.mapper.map(action, args, text, facts, internal)
        if self.llm is None or (mapped is not None and mapped.ambiguous is None):
            await self._deterministic(rec, action, args, text, facts, mapped)
            if self.llm is not None and rec.status == "failed":
                tried = self._tried(rec)
                rec.thoughts.append(f"(the mapped skills failed: {rec.error}; the LLM executor takes over)")
                rec.grounded_by, rec.grounding = "llm_recovery", f"{rec.grounding}; failed: {rec.error}: {rec.reason}"
                await self._react_guarded(rec, action, args, text, self._last_facts or facts, feedback, tried)
        else:
            rec.grounded_by = "llm"
            rec.grounding = mapped.ambiguous if mapped is not None else "the mapper found no skill for the step"
            await self._react_guarded(rec, action, args, text, facts, feedback, None)
        self.observations.append(f"step {index + 1} {step}: {rec.status}"
                                 + (f" ({rec.error}: {rec.reason})" if rec.status == "failed" else ""))
        del self.observations[:-8]
        return rec

    @staticmethod
    def _tried(rec: StepRecord) -> tuple[str, str, str]:
        """What the mapper did before the LLM took over: its grounding, the calls it ran, the failure."""
        calls = "; ".join(f"{c.skill}({', '.join(f'{k}={v}' for k, v in c.args.items())}) -> "
                          + ("ok" if c.success else f"FAILED {c.error}: {c.observation[:200]}") for c in rec.calls)
        return rec.summary or rec.grounding, calls, f"{rec.error}: {rec.reason}"

    async def _react_guarded(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                             feedback: str | None, tried: tuple[str, str, str] | None) -> None:
        """The ReAct loop; on an LLM failure the mapper grounds the step (when it has not tried yet)."""
        rec.status, rec.error, rec.reason, rec.summary = "done", None, None, ""
        try:
            await self._react(rec, action, args, text, facts, feedback, tried)
        except TapasError as exc:  # an LLM failure: map deterministically, say so
            log.warning("executor LLM failed on step %s: %s", rec.index, exc)
            rec.thoughts.append(f"(the LLM failed: {exc.code}: {exc.message[:200]}; mapping deterministically)")
            if tried is not None:  # the mapper's skills already failed: the step fails with their error
                rec.status, rec.error = "failed", rec.calls[-1].error if rec.calls and rec.calls[-1].error else "llm_error"
                rec.reason = f"the mapped skills failed and the LLM executor failed ({exc.code})"
                return
            rec.grounded_by = "deterministic_fallback"
            await self._deterministic(rec, action, args, text, self._last_facts if rec.calls else facts)
            if rec.status == "done":
                rec.summary += " (after an LLM error)"

    async def _call(self, rec: StepRecord, skill: str, args: dict[str, Any]) -> SkillResult:
        res = await self.run_skill(skill, args)
        rec.calls.append(SkillCall.of(res))
        self._last_facts = list(res.facts)
        return res

    async def _deterministic(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                             plan: StepPlan | None = None) -> None:
        plan = plan or self.mapper.map(action, args, text, facts)
        if plan is None:
            rec.status, rec.error = "failed", "unmappable_step"
            rec.reason = (f"no skill matches {rec.step!r} ({text!r}); skills: "
                          + ", ".join(s.name for s in self.view.skills) + "; objects: " + ", ".join(self.view.names()))
            return
        rec.thoughts.append(f"mapped: {plan.note}" + (f" (a guess: {plan.ambiguous})" if plan.ambiguous else ""))
        rec.grounding = rec.grounding or plan.note
        current = list(facts)
        budget = self.max_turns
        for skill, bound in plan.calls:
            res = None
            for tries in range(3):  # the call, and again after each of up to two repairs (chained causes)
                if budget <= 0:
                    rec.status, rec.error = "failed", "turn_limit"
                    rec.reason = f"{self.max_turns} skill calls did not complete the step"
                    return
                budget -= 1
                res = await self._call(rec, skill, bound)
                current = list(res.facts) or current
                rec.turns += 1
                if res.success:
                    break
                fix = self.mapper.repair(res, current) if tries < 2 else []
                if not fix or budget < len(fix) + 1:
                    break
                rec.thoughts.append(f"{skill} failed ({res.error}); repair: " + ", ".join(f"{s}({a})" for s, a in fix))
                ok = True
                for fs, fa in fix:
                    budget -= 1
                    r2 = await self._call(rec, fs, fa)
                    current = list(r2.facts) or current
                    if not r2.success:
                        ok = False
                        break
                if not ok:
                    break
            assert res is not None
            if not res.success:
                rec.status, rec.error = "failed", res.error or "step_failed"
                rec.reason = f"{skill}({', '.join(f'{k}={v}' for k, v in bound.items())}): {res.observation}"
                return
        missing = [f for f in plan.expect if f not in current]
        if missing:
            rec.status, rec.error = "failed", "effect_not_observed"
            rec.reason = f"{plan.note}: the skills ran but {', '.join(missing)} does not hold"
            return
        rec.status = "done"
        rec.summary = plan.note

    async def _react(self, rec: StepRecord, action: str, args: list[str], text: str, facts: list[str],
                     feedback: str | None, tried: tuple[str, str, str] | None = None) -> None:
        assert self.llm is not None
        mapped, ran, failed = tried or ("", "", "")
        user = render("executor.user", NUMBER=rec.index + 1, TEXT=text, STEP=rec.step, WORLD=self.view.world,
                      LIBRARY=self.view.library_text(), FACTS=" ".join(facts) or "(none)",
                      EARLIER="\n".join(f"- {o}" for o in self.observations), MAPPED=mapped, RAN=ran, FAILED=failed,
                      FEEDBACK=feedback)
        transcript = Transcript(messages=[Message.user(user)])
        nudged = ended = False

        async def go_on(nudge: bool = False) -> Any:
            """After each turn; with ``nudge`` after a reply without a tool call (nudged once, then given
            up): the turn limit (``max_turns`` LLM calls) fails the step."""
            nonlocal nudged
            if (nudge and nudged) or sum(m.role == "assistant" for m in transcript.messages) >= self.max_turns:
                rec.status, rec.error = "failed", "turn_limit"
                rec.reason = f"no step_done / step_failed within {self.max_turns} turns"
                return None
            if nudge:
                nudged = True
                transcript.messages.append(Message.user(render("executor.nudge")))
            return CONTINUE

        try:
            await converse(self.llm, Message.system(system_prompt("executor")), transcript,
                           Toolbox.of(self._tools(rec)), on_reply=lambda _: go_on(nudge=True), after_tools=go_on)
            ended = True
        finally:  # the LLM's part of the record: its calls (one that failed or was cancelled too), its reasoning
            replies = [m for m in transcript.messages if m.role == "assistant"]
            rec.llm_calls = rec.turns = len(replies) + (0 if ended or transcript.pending else 1)
            rec.thoughts += [m.content.strip()[:2000] for m in replies if m.content.strip()]

    def _tools(self, rec: StepRecord) -> list[Tool]:
        """run_skill, step_done and step_failed for the step ``rec`` (the two last end the loop)."""

        async def run(a: RunSkillArgs) -> ToolResult:
            sargs = a.args
            if isinstance(sargs, list):  # by position: the skill's parameters in order
                sk = self.view.skill(a.skill)
                sargs = {p.name: v for p, v in zip(sk.parameters, sargs)} if sk else {"_": sargs}
            res = await self._call(rec, a.skill, dict(sargs))
            return ToolResult(_observation(res), is_error=not res.success)

        async def done(a: StepDone) -> ToolResult:
            last = rec.calls[-1] if rec.calls else None
            if last is not None and not last.success:
                rec.status, rec.error = "failed", last.error or "step_failed"
                rec.reason = f"step_done was called but the last skill failed: {last.skill}: {last.observation}"
            else:
                rec.status, rec.summary = "done", a.summary[:500]
            return ToolResult("the step ended", stop=True)

        async def failed(a: StepFailed) -> ToolResult:
            rec.status, rec.error = "failed", (rec.calls[-1].error if rec.calls and rec.calls[-1].error
                                               else "step_failed")
            rec.reason = (a.reason or "the executor gave up")[:500]
            return ToolResult("the step ended", stop=True)

        return [Tool("run_skill", RunSkillArgs, run), Tool("step_done", StepDone, done),
                Tool("step_failed", StepFailed, failed)]
