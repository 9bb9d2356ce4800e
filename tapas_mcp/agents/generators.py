"""The three generator agents of TAPAS (Domain, Initial State, Goal State) and their loop.

Every generation runs: LLM (tool calls are executed and answered) -> code -> deterministic checks
(gate + sandboxed build, issues fed back up to ``max_fix_attempts`` times) -> Critic (σ ≥ τ
accepts; else the feedback is fed back, up to ``max_iterations``; a revision that never passes the
checks, or the iteration limit, ends with the best valid answer so far and the outcome says so) ->
commit through the session's :class:`~tapas_mcp.agents.models.ModelWorkspace` (author = the agent,
reason, diff, downstream re-check). Nothing is committed before that, so an error mid-loop leaves
the workspace at its last committed version.

The loop state is a :class:`~tapas_mcp.agents.models.Conversation`: when a tool call must wait for
the user (``NeedsInput``), the conversation is handed up with the exception and continues, in a
later call, with the answer as that tool call's result.
"""

from __future__ import annotations

import functools
import json
import logging
import re
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict

from tapas_mcp.agents.critic import Critic
from tapas_mcp.agents.models import (
    ADAPTATION_REQUESTS,
    AdaptationRecord,
    AgentFailure,
    AskUser,
    Assumption,
    Conversation,
    NeedsInput,
    Question,
    RecordAssumption,
    RejectRequest,
    StageOutcome,
)
from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import CONTINUE, Tool, Toolbox, ToolResult, converse
from tapas_mcp.llm import LLMResponse, Message
from tapas_mcp.results import CodeIssue, ModelBuild, ModelSummary, Stage

log = logging.getLogger("tapas_mcp.agents")

if TYPE_CHECKING:  # pragma: no cover
    from tapas_mcp.agents.session import AgentSession

__all__ = [
    "Generator",
    "DomainGenerator",
    "InitialStateGenerator",
    "GoalGenerator",
    "GENERATORS",
    "extract_code",
    "format_issues",
]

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


class _AnyArgs(BaseModel):
    model_config = ConfigDict(extra="allow")


class _Rejected(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def default_assumptions(summary: ModelSummary | None, agent: str) -> list[Assumption]:
    """The defaults every formulation takes (listed, never asked): unstated Boolean facts are false
    (closed world), unstated numeric fluents start at their default (the natural lowest value)."""
    if summary is None:
        return []
    out = []
    for f in summary.fluents:
        set_true = [v for v in summary.initial_values if v.startswith(f"{f.name}(") or v.startswith(f"{f.name} ")]
        if f.type == "bool" and f.default in (None, "false"):
            where = f"; it holds for none initially" if not set_true else f"; set true for {len(set_true)}"
            out.append(Assumption(what=f"{f.name} is false wherever the initial state does not set it "
                                       f"(closed-world assumption{where})", part="initial_state", agent=agent,
                                  kind="closed_world"))
        elif f.type != "bool" and f.default is not None:
            out.append(Assumption(what=f"{f.name} starts at {f.default} wherever the initial state does not set it",
                                  part="initial_state", agent=agent, kind="lowest_value"))
    return out


class _MemoryJudge:
    """The memory judge's backend, its calls accounted as ``memory_judge`` (not as the recalling agent)."""

    def __init__(self, backend: Any) -> None:
        self.backend = backend

    def complete(self, request: Any) -> Any:
        return self.backend.complete(request.model_copy(update={"metadata": {**request.metadata,
                                                                             "agent": "memory_judge"}}))


# ------------------------------------------------------------------------------------ base


class Generator:
    """Base class: one agent writing one stage."""

    stage: Stage
    part: str  #: how its task names the stage
    tool_names: tuple[str, ...] = ()

    def __init__(self, session: "AgentSession") -> None:
        self.s = session
        self.critic = Critic(session)
        self._summaries: dict[str, ModelSummary | None] = {}  # code -> summary of its passing build

    @property
    def agent(self) -> str:
        return self.stage.agent

    # -- to override ---------------------------------------------------------------------
    def task_text(self, description: str | None, requester: str | None = None, tool: str | None = None,
                  arguments: dict[str, str] | None = None) -> str:
        """The task (the critic's view; the critic adds the user's answers when it reviews); with
        ``requester``, the change it requested."""
        return render("generator.task", PART=self.part, DESCRIPTION=description or "(see the current code)",
                      REQUESTER=requester, TOOL=tool, ARGUMENTS=": ".join((arguments or {}).values()))

    def context_text(self) -> str:
        """The upstream parts this agent works from."""
        return "".join(_block(f"The {s.value.replace('_', ' ')} code", self.s.code(s)) for s in self.stage.upstream)

    # -- the two entry points --------------------------------------------------------------
    async def generate(self, description: str | None, *, instruction: str | None = None) -> StageOutcome:
        """(Re)write this stage from its description (and an optional instruction), then commit."""

        async def first_message() -> tuple[str, list[str]]:
            current = self.s.code(self.stage)
            if not description and not current:
                raise AgentFailure(f"the {self.agent} has no description to work from",
                                   hint=f"pass a natural-language description for the {self.stage.value}")
            verdicts, memory_block = await self.memories_for(description)
            return self._user_message(description, current, instruction, MEMORIES=memory_block), verdicts

        reason = instruction or f"generated by the {self.agent} from the description"
        outcome, _ = await self._run(first_message, reason=reason, task=self.task_text(description))
        return outcome

    async def adapt(self, tool: str, arguments: dict[str, str], requester: str) -> AdaptationRecord:
        """Apply (new version with reason and diff) or reject a downstream agent's request."""
        before = self.s.version(self.stage)

        def record(decision: str, reason: str, version: int | None = before, diff: str | None = None):
            return AdaptationRecord(tool=tool, requester=requester, target=self.stage.value, arguments=arguments,
                                    decision=decision, reason=reason, version=version, diff=diff)

        if self.s.code(self.stage) is None:
            return record("failed", f"there is no {self.stage.value} yet to change", None)
        call = ", ".join(f"{k}={v!r}" for k, v in arguments.items())
        description = self.s.memory.descriptions.get(self.stage.value)

        async def first_message() -> tuple[str, list[str]]:
            return self._user_message(description, self.s.code(self.stage), None, REQUESTER=requester, TOOL=tool,
                                      CALL=call), []

        reason = f"{requester}: {tool}({call})"
        task = self.task_text(description, requester, tool, arguments)
        try:
            outcome, _ = await self._run(first_message, reason=reason, task=task, adapting=True)
        except _Rejected as rej:
            await self.s.progress(f"{self.agent}: rejected {tool}: {rej.reason}")
            return record("rejected", rej.reason)
        self.s.add_outcome(outcome)
        if outcome.status == "invalid":
            return record("failed", outcome.note or "no valid code")
        if outcome.status == "unchanged":
            return record("rejected", f"the {self.agent} returned the {self.stage.value} unchanged")
        return record("applied", reason, outcome.version, outcome.diff)

    def whole_task(self, description: str | None) -> str:
        """The whole task as the memory sees it: every part's description (this one's given now)
        and the names the model already has (types, objects and fluents in the code)."""
        descs = dict(self.s.memory.descriptions)
        if description:
            descs[self.stage.value] = description
        lines = [f"{st.value.replace('_', ' ')}: {descs[st.value].strip()}" for st in Stage if descs.get(st.value)]
        names: list[str] = []
        for st in self.stage.upstream:
            names += re.findall(r'(?:Fluent|Object|UserType)\(\s*"([^"]+)"', self.s.code(st) or "")
        if names:
            lines.append("the model names: " + ", ".join(dict.fromkeys(names)))
        return "\n".join(lines)

    async def memories_for(self, description: str | None) -> tuple[list, str]:
        """Procedural memories for this task (the workspace decides which agents use them; setting
        ``memory_agents``, default: the goal generator), recalled with the whole task in view (:meth:`whole_task`);
        the candidates are judged by the LLM (``memory_judge``), a reason per memory applied or
        declined, and the applied ones go into the prompt. A memory failure never stops
        generation (logged, no memories)."""
        task = self.whole_task(description)
        if not task:
            return [], ""
        try:
            verdicts, block = await self.s.workspace.recall(task, self.agent,
                                                               _MemoryJudge(self.s.backend_for("memory_judge")))
        except Exception:
            log.warning("procedural memory unavailable; generating without it", exc_info=True)
            return [], ""
        if verdicts:
            self.s.memory.event(f"{self.agent}: {len(verdicts)} memories recalled, "
                                f"{sum(v.applied for v in verdicts)} applied")
        return verdicts, block

    def _user_message(self, description: str | None, current: str | None, instruction: str | None,
                      **request: str) -> str:
        """The first message (``request``: MEMORIES, or the REQUESTER, TOOL and CALL of a change request)."""
        mem = self.s.memory
        return render("generator.user", CONTEXT=self.context_text().strip(), STAGE=self.stage.value,
                      DESCRIPTION=description.strip() if description else None, VERSION=self.s.version(self.stage),
                      CURRENT=current.strip() if current else None, FACTS=mem.facts_text(), RECENT=mem.recent_text(),
                      INSTRUCTION=instruction, **({"MEMORIES": None, "REQUESTER": None} | request))

    # -- the loop ------------------------------------------------------------------------
    async def _run(self, first_message: Callable[[], Awaitable[tuple[str, list[str]]]], *, reason: str, task: str,
                   adapting: bool = False) -> tuple[StageOutcome, str | None]:
        """One generation (replayed when it completed before a suspension; continued when it was
        suspended); commits the result. Raises _Rejected (adapting only) and NeedsInput."""
        s = self.s
        run, recorded, conv = s.enter_run()
        if recorded is not None:
            if "rejected" in recorded:
                raise _Rejected(recorded["rejected"])
            return s.replayed(StageOutcome.model_validate(recorded["outcome"])), recorded.get("code")
        if conv is None:
            user, verdicts = await first_message()
            conv = Conversation(run=run, agent=self.agent, stage=self.stage.value, adapting=adapting, reason=reason,
                                task=task, messages=[Message.user(user)], memory_verdicts=verdicts,
                                memories=[v.summary for v in verdicts if v.applied])
        system = Message.system(system_prompt(self.agent, tau=s.options.tau, ask=s.options.ask))
        try:
            outcome, code = await converse(s.llm(self.agent), system, conv, self._toolbox(conv),
                                           on_reply=functools.partial(self._reply, conv),
                                           after_tools=functools.partial(self._budget, conv))
        except _Rejected as rej:
            s.journal[str(run)] = {"rejected": rej.reason}
            raise
        except NeedsInput as q:
            q.frames.insert(0, conv)
            raise
        outcome.memories = conv.memories
        outcome.memory_verdicts = conv.memory_verdicts
        outcome.assumptions = [*conv.assumptions, *(self.default_assumptions(code) if code else [])]
        s.journal[str(run)] = {"outcome": outcome.model_dump(mode="json"), "code": code}
        return outcome, code

    def default_assumptions(self, code: str) -> list[Assumption]:
        """Assumptions of the committed code that no agent records (the Initial State Generator: the
        closed-world and lowest-value defaults)."""
        return []

    def _toolbox(self, conv: Conversation) -> Toolbox:
        """The tools of this conversation: ``tool_names`` (+ ``reject_request`` when adapting); with
        the ask policy ``never`` a call of ``ask_user`` (not offered) is answered with what to do instead."""
        opts = self.s.options

        def budgeted(handler: Callable[[Any], Awaitable[Any]]) -> Callable[[Any], Awaitable[Any]]:
            async def run(args: Any) -> Any:
                if conv.turns > opts.max_tool_turns:
                    return ToolResult(render("generator.tools", "budget_spent"), is_error=True)
                return await handler(args)
            return run

        def request(name: str) -> Callable[[Any], Awaitable[ToolResult]]:
            async def run(args: Any) -> ToolResult:
                rec, text = await self.s.request(name, self.agent, args.model_dump())
                return ToolResult(text, is_error=rec.decision not in ("applied", "rejected"))
            return run

        async def reject(args: RejectRequest) -> ToolResult:
            raise _Rejected(args.reason or "no reason given")

        async def record(args: RecordAssumption) -> str:
            conv.assumptions.append(Assumption(what=args.what, objects=args.objects, part=args.part or self.stage.value,
                                               agent=self.agent))
            return render("generator.tools", "recorded")

        async def unavailable(args: Any) -> ToolResult:
            return ToolResult(render("generator.tools", "ask_unavailable"), is_error=True)

        tools = {name: Tool(name, model, budgeted(request(name))) for name, (model, _) in ADAPTATION_REQUESTS.items()}
        tools.update(ask_user=Tool("ask_user", AskUser, budgeted(self._ask_user)),
                     record_assumption=Tool("record_assumption", RecordAssumption, record),
                     reject_request=Tool("reject_request", RejectRequest, reject))
        names = [*self.tool_names, *(["reject_request"] if conv.adapting else [])]
        if opts.ask == "never":  # nobody to ask: the agent chooses and records an assumption
            names = [n for n in names if n != "ask_user"]
            tools["ask_user"] = Tool("ask_user", _AnyArgs, unavailable, offered=False)
            return Toolbox.of([*(tools[n] for n in names), tools["ask_user"]])
        return Toolbox.of(tools[n] for n in names)

    async def _budget(self, conv: Conversation) -> Any:
        """After each answered tool turn: past the budget the agent is told to write the code; two
        turns later it fails."""
        opts = self.s.options
        if conv.turns > opts.max_tool_turns + 2:
            raise AgentFailure(f"the {self.agent} kept calling tools after its budget of "
                               f"{opts.max_tool_turns} turns", hint="simplify the description or pass code")
        if conv.turns > opts.max_tool_turns:
            conv.messages.append(Message.user(render("generator.feedback", "budget")))
        return CONTINUE

    def _outcome(self, conv: Conversation, status: str, **kw: Any) -> StageOutcome:
        return StageOutcome(stage=self.stage.value, agent=self.agent, status=status, critic_scores=conv.scores,
                            iterations=len(conv.scores), fix_rounds=conv.fix_rounds, **kw)

    async def _reply(self, conv: Conversation, resp: LLMResponse) -> Any:
        """A reply without tool calls: its code is checked (issues fed back) and reviewed by the critic
        (feedback fed back) until the best valid answer is committed: (outcome, code) or CONTINUE."""
        s, opts = self.s, self.s.options
        code = extract_code(resp.text)
        if code is None:
            build = ModelBuild(ok=False, stage=self.stage.value, issues=[CodeIssue(
                part=self.stage.value, kind="output", message="the reply contains no ```python code block")])
        else:
            build = await s.workspace.check(self.stage, code)
            if build.ok:
                self._summaries[code] = build.summary
        if not build.ok:
            conv.fixes += 1
            conv.fix_rounds += 1
            await s.progress(f"{self.agent}: iteration {conv.iteration}, check failed "
                             f"({conv.fixes}/{opts.max_fix_attempts})")
            if conv.fixes < opts.max_fix_attempts:
                conv.messages.append(Message.user(render("generator.feedback", "fix", STAGE=self.stage.value,
                                                         ISSUES=format_issues(build.issues))))
                return CONTINUE
            await s.progress(f"{self.agent}: no valid code after {opts.max_fix_attempts} fix rounds")
            if conv.best is None:
                return self._outcome(conv, "invalid", version=s.version(self.stage), issues=build.issues[:10],
                                     note=f"the {self.agent} did not produce code that passes the checks; "
                                          "nothing was committed"), None
            return await self._commit(conv, f"the revision of iteration {conv.iteration} did not pass the checks: "
                                            f"proceeding with the best valid answer (critic σ={conv.best[0]:.2f} "
                                            f"< τ={opts.tau:g})")
        conv.fixes = 0
        verdict = await self.critic.review(author=self.agent, stage=self.stage.value, task=conv.task, code=code,
                                           context=self.context_text())
        conv.scores.append(verdict.score)
        if conv.best is None or verdict.score >= conv.best[0]:
            conv.best = (verdict.score, code, verdict.feedback)
        ok = verdict.score >= opts.tau
        await s.progress(f"{self.agent}: iteration {conv.iteration}/{opts.max_iterations}, critic σ="
                         f"{verdict.score:.2f} (τ={opts.tau:g}){' accepted' if ok else ''}")
        if ok:
            return await self._commit(conv)
        if conv.iteration == opts.max_iterations:
            return await self._commit(conv, f"iteration limit {opts.max_iterations} reached with critic "
                                            f"σ={verdict.score:.2f} < τ={opts.tau:g}: proceeding with the best valid "
                                            f"answer (σ={conv.best[0]:.2f})")
        conv.iteration += 1
        conv.messages.append(Message.user(render("generator.feedback", "revise", SCORE=f"{verdict.score:.2f}",
                                                 TAU=f"{opts.tau:g}", FEEDBACK=verdict.feedback,
                                                 STAGE=self.stage.value)))
        return CONTINUE

    async def _commit(self, conv: Conversation, below: str | None = None) -> tuple[StageOutcome, str | None]:
        """Commit the best valid answer (``below``: why it is accepted below the threshold)."""
        s = self.s
        if below:
            s.note(f"{self.agent}: {below}")
        _, code, feedback = conv.best
        res = await s.workspace.commit(self.stage, code, author=self.agent, reason=conv.reason[:1900])
        if not res.accepted:  # the model changed under us and the code no longer fits
            return self._outcome(conv, "invalid", version=res.version, issues=res.issues[:10], note=res.note), None
        s.memory.event(f"{self.agent} committed {self.stage.value} v{res.version}: {conv.reason[:120]}")
        if res.broken_downstream:
            s.note(f"after {self.stage.value} v{res.version} the existing {res.broken_downstream} no longer builds")
        status = "unchanged" if res.unchanged else ("accepted_below_threshold" if below else "accepted")
        return self._outcome(conv, status, version=res.version, diff=res.diff, critic_feedback=feedback,
                             note=below), code

    async def _ask_user(self, args: AskUser) -> str:
        """The ``ask_user`` tool: :meth:`ask` (when it suspends, this call stays pending)."""
        questions: list[Question] = []
        for i, q in enumerate(args.questions):
            qid = re.sub(r"\W", "_", q.id or f"q{i + 1}")[:64] or f"q{i + 1}"
            if qid[0].isdigit():
                qid = "q_" + qid
            questions.append(Question(id=qid, question=q.question or qid, type=q.type))
        answers = await self.ask(questions, args.why)
        return render("generator.tools", "answered", ANSWERS=json.dumps(answers, indent=1))

    async def ask(self, questions: list[Question], why: str = "") -> dict[str, Any]:
        """This agent asks the user: facts the user already gave are answered from memory; the rest
        are elicited, or the work is suspended (``NeedsInput``)."""
        mem = self.s.memory
        known = {q.id: mem.facts[q.id] for q in questions if q.id in mem.facts}
        todo = [q for q in questions if q.id not in mem.facts]
        answers: dict[str, Any] = dict(known)
        if todo:
            got = None
            if self.s.elicit is not None:
                await self.s.progress(f"{self.agent}: asking the user ({len(todo)} question(s))")
                got = await self.s.elicit(why or "The planner needs a few facts to model the initial state.", todo)
            if not got or any(q.id not in got for q in todo):
                raise NeedsInput(self.agent, self.stage.value, todo, why)
            for q in todo:
                mem.facts[q.id] = got[q.id]
                mem.questions[q.id] = q.question
                answers[q.id] = got[q.id]
            mem.event(f"the user answered {', '.join(q.id for q in todo)}")
        return answers


# ------------------------------------------------------------------------------------ agents


class DomainGenerator(Generator):
    stage = Stage.DOMAIN
    part = "planning domain"
    tool_names = ("record_assumption",)


class InitialStateGenerator(Generator):
    stage = Stage.INITIAL_STATE
    part = "initial state"
    tool_names = ("ask_user", "record_assumption", "missing_or_incorrect_fluent", "action_modification")

    def default_assumptions(self, code: str) -> list[Assumption]:
        return default_assumptions(self._summaries.get(code), self.agent)


class GoalGenerator(Generator):
    stage = Stage.GOAL
    part = "goal"
    tool_names = ("record_assumption", "missing_or_incorrect_fluent", "action_modification", "missing_objects")


GENERATORS: dict[Stage, type[Generator]] = {g.stage: g for g in (DomainGenerator, InitialStateGenerator, GoalGenerator)}
