"""The three generator agents of TAPAS (Domain, Initial State, Goal State) and their loop.

Every generation runs: LLM (tool calls are executed and answered) -> code -> deterministic checks
(gate + sandboxed build, issues fed back up to ``max_fix_attempts`` times) -> Critic (σ ≥ τ
accepts; else the feedback is fed back, up to ``max_iterations``; then the latest valid answer is
used and the outcome says so) -> commit through :func:`tapas_mcp.ops.authoring.submit_stage`
(author = the agent, reason, diff, downstream re-check). Nothing is committed before that, so an
error mid-loop leaves the workspace at its last committed version.
"""

from __future__ import annotations

import json
import logging
import os
import re
from typing import TYPE_CHECKING, Any

import anyio

from tapas_mcp.agents.critic import Critic
from tapas_mcp.agents.models import (
    AGENT_FOR_STAGE,
    AdaptationRecord,
    AgentFailure,
    NeedsInput,
    Question,
    StageOutcome,
)
from tapas_mcp.agents.prompts import system_prompt
from tapas_mcp.llm import Message, ToolCall, ToolSpec
from tapas_mcp.planning import api
from tapas_mcp.results import CodeIssue, CodePart, ModelBuild

log = logging.getLogger("tapas_mcp.agents")

if TYPE_CHECKING:  # pragma: no cover
    from tapas_mcp.agents.session import AgentSession

__all__ = [
    "Generator",
    "DomainGenerator",
    "InitialStateGenerator",
    "GoalGenerator",
    "GENERATORS",
    "TOOL_SPECS",
    "extract_code",
    "format_issues",
]

# ------------------------------------------------------------------------------------ tools

_STR = {"type": "string"}
TOOL_SPECS: dict[str, ToolSpec] = {
    "missing_or_incorrect_fluent": ToolSpec(
        name="missing_or_incorrect_fluent",
        description="Request the addition or modification of a fluent in the domain (the Domain Generator "
                    "applies it or rejects it with a reason). Use it instead of assuming.",
        parameters={"type": "object", "properties": {"fluent_name": _STR, "fluent_description": _STR},
                    "required": ["fluent_name", "fluent_description"]},
    ),
    "action_modification": ToolSpec(
        name="action_modification",
        description="Request a modification of an existing domain action (preconditions, effects, parameters).",
        parameters={"type": "object", "properties": {"action_name": _STR, "change_description": _STR},
                    "required": ["action_name", "change_description"]},
    ),
    "missing_objects": ToolSpec(
        name="missing_objects",
        description="Request the addition of objects the goal needs to the initial state.",
        parameters={"type": "object", "properties": {"object_type": _STR, "object_description": _STR},
                    "required": ["object_type", "object_description"]},
    ),
    "ask_user": ToolSpec(
        name="ask_user",
        description="Ask the user for facts the description does not give (never assume them).",
        parameters={
            "type": "object",
            "properties": {
                "questions": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {
                            "id": {"type": "string", "description": "answer key, a Python identifier"},
                            "question": _STR,
                            "type": {"type": "string", "enum": ["string", "number", "integer", "boolean"]},
                        },
                        "required": ["id", "question"],
                    },
                },
                "why": _STR,
            },
            "required": ["questions"],
        },
    ),
    "reject_request": ToolSpec(
        name="reject_request",
        description="Reject the change request (a false positive): nothing changes; give the reason.",
        parameters={"type": "object", "properties": {"reason": _STR}, "required": ["reason"]},
    ),
}

_ARG_NAMES = {
    "missing_or_incorrect_fluent": ("fluent_name", "fluent_description"),
    "action_modification": ("action_name", "change_description"),
    "missing_objects": ("object_type", "object_description"),
}

# ------------------------------------------------------------------------------------ helpers

_FENCE = re.compile(r"```[ \t]*(?:python|py)?[ \t]*\n(.*?)```", re.S | re.I)


def extract_code(text: str) -> str | None:
    """The code of a reply: the longest fenced block, or the bare text when it looks like UP code."""
    blocks = [b.strip() for b in _FENCE.findall(text or "") if b.strip()]
    if blocks:
        return max(blocks, key=len) + "\n"
    bare = (text or "").strip()
    if bare and "```" not in bare and ("problem" in bare or "Fluent(" in bare) and "\n" in bare + "\n":
        return bare + "\n"
    return None


def format_issues(issues: list[CodeIssue], limit: int = 8) -> str:
    lines = []
    for i in issues[:limit]:
        where = f"{i.part} line {i.line}" if i.line else i.part
        src = f"  `{i.source_line.strip()}`" if i.source_line else ""
        hint = f" Hint: {i.hint}" if i.hint else ""
        lines.append(f"- [{i.kind}] {where}: {i.message}{src}{hint}")
    more = f"\n(and {len(issues) - limit} more)" if len(issues) > limit else ""
    return "\n".join(lines) + more


def _block(title: str, code: str | None) -> str:
    return f"{title}:\n```python\n{code.strip()}\n```\n" if code else ""


class _Rejected(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# ------------------------------------------------------------------------------------ base


class Generator:
    """Base class: one agent writing one stage."""

    agent: str = ""
    stage: str = ""
    tool_names: tuple[str, ...] = ()

    def __init__(self, session: "AgentSession") -> None:
        self.s = session
        self.critic = Critic(session)

    # -- to override ---------------------------------------------------------------------
    def task_text(self, description: str | None) -> str:
        raise NotImplementedError

    def context_text(self) -> str:
        """The upstream parts this agent works from."""
        return ""

    # -- the loop ------------------------------------------------------------------------
    def _tools(self, adapting: bool) -> list[ToolSpec]:
        names = list(self.tool_names) + (["reject_request"] if adapting else [])
        return [TOOL_SPECS[n] for n in names]

    async def generate(self, description: str | None, *, instruction: str | None = None) -> StageOutcome:
        """(Re)write this stage from its description (and an optional instruction), then commit."""
        current = self.s.code(self.stage)
        if not description and not current:
            raise AgentFailure(f"the {self.agent} has no description to work from",
                               hint=f"pass a natural-language description for the {self.stage}")
        memories, memory_block = await self.memories_for(description)
        user = self._user_message(description, current, instruction, extra=memory_block)
        reason = instruction or f"generated by the {self.agent} from the description"
        outcome, _ = await self._run(user, reason=reason, task=self.task_text(description))
        outcome.memories = memories
        return outcome

    async def memories_for(self, description: str | None) -> tuple[list[str], str]:
        """Procedural memories for this task (``TAPAS_MEMORY_AGENTS`` lists the agents that use them,
        default: the goal generator): retrieved by cosine similarity above the threshold and given to
        the agent, which applies the relevant ones and ignores the others. A memory failure never
        stops generation (logged, no memories)."""
        if not description or self.agent not in _memory_agents():
            return [], ""
        try:
            app = await anyio.to_thread.run_sync(_recall, self.s.rt, description, self.agent)
        except Exception:
            log.warning("procedural memory unavailable; generating without it", exc_info=True)
            return [], ""
        if not app.accepted:
            return [], ""
        self.s.memory.event(f"{self.agent}: {len(app.accepted)} memories retrieved")
        block = app.instructions + ("\nThese come from earlier tasks: apply each one that concerns this task "
                                    "(add the goals or constraints it asks for) and ignore those that do not.\n")
        return [d.summary for d in app.accepted], block

    def _user_message(self, description: str | None, current: str | None, instruction: str | None,
                      extra: str = "") -> str:
        mem = self.s.memory
        pieces = [
            self.context_text(),
            f"Task ({self.stage} description):\n{description.strip()}\n" if description else "",
            _block(f"The current {self.stage} code (version {self.s.version(self.stage)}); revise it", current),
            mem.facts_text(),
            mem.recent_text(),
            f"Instruction: {instruction}\n" if instruction else "",
            extra,
            f"Write the complete {self.stage} part now (or call a tool first if the model lacks something).",
        ]
        return "\n".join(p for p in pieces if p)

    async def _run(self, user: str, *, reason: str, task: str, adapting: bool = False) -> tuple[StageOutcome, str | None]:
        """Generation + validation + critic loop; commits the result. Raises _Rejected (adapting only)."""
        opts = self.s.options
        messages = [Message.system(system_prompt(self.agent, tau=opts.tau)), Message.user(user)]
        tools = self._tools(adapting)
        scores: list[float] = []
        feedback = None
        fix_rounds = 0
        best: tuple[float, str, str] | None = None  # (σ, code, feedback) of the best valid answer so far
        status = "accepted"
        note = None
        for iteration in range(1, opts.max_iterations + 1):
            code, build, fixes = await self._produce(messages, tools, iteration)
            fix_rounds += fixes
            if not build.ok:
                await self.s.progress(f"{self.agent}: no valid code after {opts.max_fix_attempts} fix rounds")
                if best is None:
                    return StageOutcome(stage=self.stage, agent=self.agent, status="invalid",
                                        version=self.s.version(self.stage), critic_scores=scores,
                                        iterations=iteration, fix_rounds=fix_rounds, issues=build.issues[:10],
                                        note=f"the {self.agent} did not produce code that passes the checks; "
                                             "nothing was committed"), None
                status = "accepted_below_threshold"
                note = (f"the revision of iteration {iteration} did not pass the checks: proceeding with the best "
                        f"valid answer (critic σ={best[0]:.2f} < τ={opts.tau:g})")
                self.s.note(f"{self.agent}: {note}")
                break
            verdict = await self.critic.review(author=self.agent, stage=self.stage, task=task, code=code,
                                               context=self.context_text())
            scores.append(verdict.score)
            if best is None or verdict.score >= best[0]:
                best = (verdict.score, code, verdict.feedback)
            ok = verdict.score >= opts.tau
            await self.s.progress(f"{self.agent}: iteration {iteration}/{opts.max_iterations}, critic σ="
                                  f"{verdict.score:.2f} (τ={opts.tau:g}){' accepted' if ok else ''}")
            if ok:
                break
            if iteration == opts.max_iterations:
                status = "accepted_below_threshold"
                note = (f"iteration limit {opts.max_iterations} reached with critic σ={verdict.score:.2f} < "
                        f"τ={opts.tau:g}: proceeding with the best valid answer (σ={best[0]:.2f})")
                self.s.note(f"{self.agent}: {note}")
                break
            messages.append(Message.user(
                f"A critic reviewed your code: score σ={verdict.score:.2f}, below the threshold τ={opts.tau:g}.\n"
                f"Feedback: {verdict.feedback}\nRevise the {self.stage} part and reply with the complete code."))
        assert best is not None
        _, code, feedback = best
        from tapas_mcp.ops.authoring import submit_stage

        res = await submit_stage(self.s.rt, self.stage, code, workspace=self.s.workspace,
                                 reason=reason[:1900], author=self.agent)
        if not res.accepted:  # the model changed under us (e.g. a concurrent commit)
            return StageOutcome(stage=self.stage, agent=self.agent, status="invalid", version=res.version,
                                critic_scores=scores, iterations=len(scores), fix_rounds=fix_rounds,
                                issues=res.issues[:10], note=res.next_step), None
        self.s.memory.event(f"{self.agent} committed {self.stage} v{res.version}: {reason[:120]}")
        if res.downstream and not all(d.ok for d in res.downstream):
            bad = next(d for d in res.downstream if not d.ok)
            self.s.note(f"after {self.stage} v{res.version} the existing {bad.stage} no longer builds")
        return StageOutcome(
            stage=self.stage, agent=self.agent, status="unchanged" if res.unchanged else status, version=res.version,
            diff=res.diff, critic_scores=scores, critic_feedback=feedback, iterations=len(scores),
            fix_rounds=fix_rounds, note=note,
        ), code

    async def _produce(self, messages: list[Message], tools: list[ToolSpec], iteration: int
                       ) -> tuple[str, ModelBuild, int]:
        """LLM turns until a reply carries code that builds (or the fix budget is spent)."""
        opts = self.s.options
        fixes = 0
        turns = 0
        while True:
            resp = await self.s.llm(self.agent, messages, tools=tools)
            messages.append(resp.to_message())
            if resp.tool_calls:
                turns += 1
                for call in resp.tool_calls:
                    text, is_error = await self._tool(call, offered=[t.name for t in tools],
                                                      allow_more=turns <= opts.max_tool_turns)
                    messages.append(Message.tool_result(call.id, text, name=call.name, is_error=is_error))
                if turns > opts.max_tool_turns + 2:
                    raise AgentFailure(f"the {self.agent} kept calling tools after its budget of "
                                       f"{opts.max_tool_turns} turns", hint="simplify the description or pass code")
                if turns > opts.max_tool_turns:
                    messages.append(Message.user("Tool budget spent: write the complete code now, without tools."))
                continue
            code = extract_code(resp.text)
            if code is None:
                build = ModelBuild(ok=False, stage=self.stage, issues=[CodeIssue(
                    part=self.stage, kind="output", message="the reply contains no ```python code block")])
            else:
                build = await self._validate(code)
            if build.ok:
                return code, build, fixes
            fixes += 1
            await self.s.progress(f"{self.agent}: iteration {iteration}, check failed ({fixes}/{opts.max_fix_attempts})")
            if fixes >= opts.max_fix_attempts:
                return code or "", build, fixes
            messages.append(Message.user(
                f"Your {self.stage} code failed the checks:\n{format_issues(build.issues)}\n"
                "Fix it and reply with the complete code in one ```python block."))

    async def _validate(self, code: str) -> ModelBuild:
        parts = [CodePart(stage=s, code=c) for s in api.STAGES[: api.STAGES.index(self.stage)]
                 if (c := self.s.code(s)) is not None]
        parts.append(CodePart(stage=self.stage, code=code))
        return await api.build_model(self.s.rt.pool, self.s.rt.settings, parts, self.stage)

    async def _tool(self, call: ToolCall, *, offered: list[str], allow_more: bool) -> tuple[str, bool]:
        """Execute one tool call of this agent's LLM; returns (result text, is_error)."""
        name = call.name
        args: dict[str, Any] = call.arguments or {}
        if name == "reject_request" and name in offered:
            raise _Rejected(str(args.get("reason") or "no reason given"))
        if name not in offered:
            return f"unknown tool {name!r}; available: {', '.join(offered) or 'none'}", True
        if not allow_more:
            return "tool budget spent: no more tool calls in this generation", True
        if name == "ask_user":
            return await self._ask_user(args), False
        keys = _ARG_NAMES[name]
        missing = [k for k in keys if not str(args.get(k) or "").strip()]
        if missing:
            return f"{name} needs the argument(s) {', '.join(missing)}", True
        rec, text = await self.s.request(name, self.agent, {k: str(args[k]) for k in keys})
        return text, rec.decision not in ("applied", "rejected")

    async def _ask_user(self, args: dict[str, Any]) -> str:
        raise NotImplementedError  # only the Initial State Generator asks

    # -- upstream role: handle a downstream request --------------------------------------
    async def adapt(self, tool: str, arguments: dict[str, str], requester: str) -> AdaptationRecord:
        """Apply (new version with reason and diff) or reject a downstream agent's request."""
        current = self.s.code(self.stage)
        before = self.s.version(self.stage)
        if current is None:
            return AdaptationRecord(tool=tool, requester=requester, target=self.stage, arguments=arguments,
                                    decision="failed", reason=f"there is no {self.stage} yet to change")
        k1, k2 = _ARG_NAMES[tool]
        request = (f"The {requester} calls `{tool}({k1}={arguments[k1]!r}, {k2}={arguments[k2]!r})`.\n"
                   "Decide: if justified, reply with the COMPLETE updated code of your part (change only what "
                   "the request needs); if it is a false positive, call `reject_request` with the reason.\n")
        user = self._user_message(self.s.memory.descriptions.get(self.stage), current, None, extra=request)
        reason = f"{requester}: {tool}({k1}={arguments[k1]!r}, {k2}={arguments[k2]!r})"
        task = (self.task_text(self.s.memory.descriptions.get(self.stage))
                + f"\nChange requested by the {requester}: {tool}: {arguments[k1]}: {arguments[k2]}")
        try:
            outcome, _ = await self._run(user, reason=reason, task=task, adapting=True)
        except _Rejected as rej:
            await self.s.progress(f"{self.agent}: rejected {tool}: {rej.reason}")
            return AdaptationRecord(tool=tool, requester=requester, target=self.stage, arguments=arguments,
                                    decision="rejected", reason=rej.reason, version=before)
        self.s.outcomes.append(outcome)
        if outcome.status == "invalid":
            return AdaptationRecord(tool=tool, requester=requester, target=self.stage, arguments=arguments,
                                    decision="failed", reason=outcome.note or "no valid code", version=before)
        if outcome.status == "unchanged":
            return AdaptationRecord(tool=tool, requester=requester, target=self.stage, arguments=arguments,
                                    decision="rejected", reason=f"the {self.agent} returned the {self.stage} unchanged",
                                    version=before)
        return AdaptationRecord(tool=tool, requester=requester, target=self.stage, arguments=arguments,
                                decision="applied", reason=reason, version=outcome.version, diff=outcome.diff)


# ------------------------------------------------------------------------------------ agents


def _memory_agents() -> set[str]:
    raw = os.environ.get("TAPAS_MEMORY_AGENTS", "goal_generator")
    return {a.strip() for a in raw.split(",") if a.strip() and a.strip() != "none"}


def _recall(rt, task: str, agent: str):
    """apply_memories on the runtime's memory store (threshold only: the agent judges)."""
    from tapas_mcp.memory.apply import apply_memories

    return apply_memories(task, rt.memory_store(), None, agent=agent)


class DomainGenerator(Generator):
    agent = "domain_generator"
    stage = "domain"
    tool_names = ()

    def task_text(self, description: str | None) -> str:
        return f"Write the planning domain for: {description or '(see the current code)'}"


class InitialStateGenerator(Generator):
    agent = "initial_state_generator"
    stage = "initial_state"
    tool_names = ("ask_user", "missing_or_incorrect_fluent", "action_modification")

    def task_text(self, description: str | None) -> str:
        facts = self.s.memory.facts_text()
        return f"Write the initial state for: {description or '(see the current code)'}" + (f"\n{facts}" if facts else "")

    def context_text(self) -> str:
        return _block("The domain code", self.s.code("domain"))

    async def _ask_user(self, args: dict[str, Any]) -> str:
        mem = self.s.memory
        raw = args.get("questions") or []
        if isinstance(raw, dict):
            raw = [raw]
        questions: list[Question] = []
        for i, q in enumerate(raw if isinstance(raw, list) else []):
            if not isinstance(q, dict):
                continue
            qid = re.sub(r"\W", "_", str(q.get("id") or f"q{i + 1}"))[:64] or f"q{i + 1}"
            if qid[0].isdigit():
                qid = "q_" + qid
            qtype = q.get("type") if q.get("type") in ("string", "number", "integer", "boolean") else "string"
            questions.append(Question(id=qid, question=str(q.get("question") or qid), type=qtype))
        if not questions:
            return "ask_user needs a non-empty list `questions` of {id, question, type}"
        known = {q.id: mem.facts[q.id] for q in questions if q.id in mem.facts}
        todo = [q for q in questions if q.id not in mem.facts]
        answers: dict[str, Any] = dict(known)
        if todo:
            why = str(args.get("why") or "")
            got = None
            if self.s.elicit is not None:
                await self.s.progress(f"{self.agent}: asking the user ({len(todo)} question(s))")
                got = await self.s.elicit(why or "The planner needs a few facts to model the initial state.", todo)
            if not got or any(q.id not in got for q in todo):
                raise NeedsInput(self.agent, self.stage, todo, why)
            for q in todo:
                mem.facts[q.id] = got[q.id]
                mem.questions[q.id] = q.question
                answers[q.id] = got[q.id]
            mem.event(f"the user answered {', '.join(q.id for q in todo)}")
        return "The user answered:\n" + json.dumps(answers, indent=1)


class GoalGenerator(Generator):
    agent = "goal_generator"
    stage = "goal"
    tool_names = ("missing_or_incorrect_fluent", "action_modification", "missing_objects")

    def task_text(self, description: str | None) -> str:
        return f"Write the goal for: {description or '(see the current code)'}"

    def context_text(self) -> str:
        return _block("The domain code", self.s.code("domain")) + _block("The initial state code",
                                                                           self.s.code("initial_state"))


GENERATORS: dict[str, type[Generator]] = {
    "domain": DomainGenerator,
    "initial_state": InitialStateGenerator,
    "goal": GoalGenerator,
}
assert all(GENERATORS[s].agent == AGENT_FOR_STAGE[s] for s in GENERATORS)
