"""MCP tools of LLM mode: the adaptation tools, ``plan_task``, and :func:`generate_tool` (the LLM
path of generate_domain / generate_initial_state / generate_goal, called by ``app.py``).

``register(mcp, current)`` adds the tools ``missing_or_incorrect_fluent``, ``action_modification``,
``missing_objects`` and ``plan_task``; ``current()`` is the server's
:class:`~tapas_mcp.ops.runtime.Runtime` (built in the lifespan; its ``llm`` services are the
backends; tests inject them with ``build_server(settings, llm=LLMServices(factory))``). The three
adaptation tools take their arguments from the same pydantic models as the agents' LLM tools.

Questions to the user, in both protocol eras (:class:`_Asking`):

* 2025-11-25 connections whose client declared elicitation: push elicitation (``ctx.elicit``);
  the agent's ``ask_user`` call gets the answer and the conversation goes on in the same call;
* 2026-07-28 connections whose client declared elicitation: the agents suspend (the conversation
  is stored in the workspace), and the tool returns an input-required result (MRTR) carrying the
  elicitation form and a request state naming the workspace and the suspension; the client's
  retry brings the answers, the same conversation continues and the same tool call finishes;
* otherwise (or declined): the result is ``needs_input`` with the questions and a ``resume``
  token, and a later call with ``answers`` continues.
"""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Awaitable, Callable
from typing import Annotated, Any

from mcp.server.mcpserver import Context
from mcp.shared.exceptions import MCPDeprecationWarning
from mcp_types import (
    CallToolResult,
    ElicitRequest,
    ElicitRequestFormParams,
    ElicitResult,
    InputRequiredResult,
    ModelHint,
    ModelPreferences,
    SamplingMessage,
    TextContent,
    ToolAnnotations,
)
from pydantic import BaseModel, Field, create_model

from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.ops.llm import (
    ADAPTATION_REQUESTS,
    ADAPTATION_TOOLS,
    AdaptationResult,
    LLMUnavailable,
    PlanTaskResult,
    Question,
    SamplingRequest,
    SamplingResult,
    UsageSnapshot,
)
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.server._adapter import Progress, fail, progress_for, run_tool
from tapas_mcp.server.tools_domains import DomainRefArg

__all__ = ["register", "generate_tool", "make_elicitor", "make_sampling_bridge", "run_llm_tool", "TOOL_NAMES",
           "AnswersArg", "Current", "MODERN_PROTOCOL"]

log = logging.getLogger("tapas_mcp.server.agents")

TOOL_NAMES = (*ADAPTATION_TOOLS, "plan_task")

#: the server's runtime (raises ``TapasError`` when the server is not running)
Current = Callable[[], Runtime]

_LLM_WRITE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=True)


# --------------------------------------------------------------------------------------------
# plumbing


_PY_TYPES = {"string": str, "number": float, "integer": int, "boolean": bool}
#: the first protocol revision without server-to-client requests (questions travel as MRTR)
MODERN_PROTOCOL = "2026-07-28"


def _form_names(questions: list[Question]) -> dict[str, str]:
    """question id -> form field name (leading underscores are not valid elicitation field names)."""
    return {q.id: (q.id if not q.id.startswith("_") else "q" + q.id) for q in questions}


def _form_text(message: str, questions: list[Question]) -> str:
    return message.strip() + "\n" + "\n".join(f"- {q.question}" for q in questions)


def make_elicitor(ctx: Context | None):
    """An ``ElicitFn`` asking through MCP elicitation, or None when the client cannot be asked."""
    if ctx is None:
        return None

    async def elicit(message: str, questions: list[Question]) -> dict[str, Any] | None:
        try:
            caps = ctx.client_capabilities
        except Exception:
            return None
        if caps is None or caps.elicitation is None:
            return None
        names = _form_names(questions)
        fields = {names[q.id]: (_PY_TYPES[q.type], Field(title=q.question, description=q.question)) for q in questions}
        model: type[BaseModel] = create_model("TapasQuestions", **fields)  # type: ignore[call-overload]
        try:
            result = await ctx.elicit(_form_text(message, questions), model)
        except Exception as exc:  # NoBackChannelError (2026-07-28 connections), unsupported, bad reply
            log.info("elicitation unavailable (%s): returning needs_input", type(exc).__name__)
            return None
        if getattr(result, "action", None) != "accept":
            return None
        data = result.data.model_dump()
        return {q.id: data[names[q.id]] for q in questions}

    return elicit


def make_sampling_bridge(ctx: Context | None):
    """A :class:`~tapas_mcp.llm.SamplingBridge` over this request's ``sampling/createMessage``
    (provider ``sampling``; deprecated in the 2026-07-28 spec, works on handshake-era connections of
    clients that declared sampling)."""
    if ctx is None:
        return None

    async def bridge(req: SamplingRequest) -> SamplingResult:
        try:
            caps = ctx.client_capabilities
        except Exception:
            caps = None
        if caps is None or caps.sampling is None:
            raise LLMUnavailable("the connected MCP client does not offer sampling",
                                 hint="configure an HTTP backend (TAPAS_LLM_PROVIDER=openai|azure|anthropic) or pass `code`")
        msgs = [SamplingMessage(role=m.role, content=TextContent(type="text", text=m.text)) for m in req.messages]
        prefs = ModelPreferences(hints=[ModelHint(name=req.model_hint)]) if req.model_hint else None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", MCPDeprecationWarning)
                res = await ctx.session.create_message(
                    msgs, max_tokens=req.max_tokens, system_prompt=req.system_prompt, temperature=req.temperature,
                    model_preferences=prefs, related_request_id=ctx.request_id)
        except Exception as exc:  # NoBackChannelError on 2026-07-28 connections, client refusal
            raise LLMUnavailable(f"MCP client sampling failed: {type(exc).__name__}: {exc}",
                                 hint="sampling needs a handshake-era connection and a client that samples; "
                                      "configure an HTTP backend or pass `code`") from None
        content = res.content[0] if isinstance(res.content, list) else res.content
        text = getattr(content, "text", "") or ""
        return SamplingResult(text=text, model=res.model, stop_reason=res.stop_reason)

    return bridge


async def run_llm_tool(current: Current, ctx: Context, tool: str, workspace: str | None,
                       args_summary: dict[str, Any],
                       fn: Callable[[Runtime, LLMServices, Any], Awaitable[BaseModel]]) -> CallToolResult:
    """The shared adapter (limit, keep-alive, structured errors, call log) with the LLM services."""
    try:
        rt = current()
    except TapasError as exc:
        return fail(exc, workspace)
    progress = progress_for(ctx)
    return await run_tool(rt, tool, workspace, args_summary, lambda: fn(rt, rt.llm, progress), progress=progress)


# --------------------------------------------------------------------------------------------
# asking the user in both protocol eras


class _Asking:
    """How this request can ask the user, and what a retry of an input-required result brought."""

    def __init__(self, ctx: Context, workspace: str | None, answers: dict[str, Any] | None) -> None:
        self.ctx = ctx
        self.modern = (ctx.protocol_version or "") >= MODERN_PROTOCOL
        try:
            caps = ctx.client_capabilities
        except Exception:
            caps = None
        self.can_elicit = caps is not None and caps.elicitation is not None
        self.workspace, self.answers, self.resume, self.declined = workspace, answers, None, False
        #: the LLM usage of the earlier rounds of this call (MRTR retries): the result reports all rounds
        self.earlier: UsageSnapshot | None = None
        raw = ctx.request_state if self.modern else None  # sealed and verified by the SDK
        if raw:
            state = json.loads(raw)
            if workspace is not None and workspace != state["workspace"]:
                raise InvalidInput("the request state names another workspace",
                                   hint="retry with the arguments of the original call")
            self.workspace, self.resume = state["workspace"], state["resume"]
            if state.get("usage"):
                self.earlier = UsageSnapshot.model_validate(state["usage"])
            reply = (ctx.input_responses or {}).get("answers")
            if isinstance(reply, ElicitResult) and reply.action == "accept" and reply.content is not None:
                self.answers = {qid: reply.content.get(name) for qid, name in state["names"].items()
                                if reply.content.get(name) is not None} | dict(answers or {})
            else:  # declined, cancelled or no reply: answer needs_input, do not ask again
                self.declined = True

    @property
    def elicit(self):
        """Push elicitation on handshake-era connections; on modern ones the agents suspend instead."""
        return None if self.modern else make_elicitor(self.ctx)

    def input_required(self, model: Any) -> InputRequiredResult | None:
        """The MRTR form for ``model``'s questions, when this client can answer one now."""
        if not (self.modern and self.can_elicit and not self.declined and model.questions
                and getattr(model, "resume", None)):
            return None
        names = _form_names(model.questions)
        schema = {"type": "object", "required": list(names.values()), "properties": {
            names[q.id]: {"type": q.type, "title": q.question, "description": q.question} for q in model.questions}}
        form = ElicitRequestFormParams(message=_form_text("The planner needs a few facts:", model.questions),
                                       requested_schema=schema)
        state = {"workspace": model.workspace, "resume": model.resume, "names": names,
                 "usage": model.llm_usage.model_dump(mode="json")}
        return InputRequiredResult(input_requests={"answers": ElicitRequest(params=form)},
                                   request_state=json.dumps(state))


async def run_asking(current: Current, ctx: Context, tool: str, workspace: str | None, answers: dict[str, Any] | None,
                     args_summary: dict[str, Any], fn: Callable[..., Awaitable[BaseModel]]
                     ) -> CallToolResult | InputRequiredResult:
    """:func:`run_llm_tool` for an operation that may ask the user: ``fn(rt, services, progress,
    workspace=, answers=, resume=, elicit=, sampling_bridge=)``; see the module docstring."""
    try:
        asking = _Asking(ctx, workspace, answers)
    except TapasError as exc:
        return fail(exc, workspace)
    box: dict[str, BaseModel] = {}

    async def work(rt: Runtime, services: LLMServices, progress: Any) -> BaseModel:
        try:
            model = await fn(rt, services, progress, workspace=asking.workspace, answers=asking.answers,
                             resume=asking.resume, elicit=asking.elicit, sampling_bridge=make_sampling_bridge(ctx))
        except TapasError as exc:
            if asking.earlier is not None and isinstance((exc.details or {}).get("llm_usage"), dict):
                this = UsageSnapshot.model_validate(exc.details["llm_usage"])
                exc.details["llm_usage"] = asking.earlier.plus(this).model_dump(mode="json")
            raise
        if asking.earlier is not None:  # one tool call from the client's view: report every round
            model.llm_usage = asking.earlier.plus(model.llm_usage)
        box["model"] = model
        return model

    result = await run_llm_tool(current, ctx, tool, asking.workspace,
                                {**args_summary, "answers": sorted(asking.answers or {})}, work)
    if not result.is_error and "model" in box:
        return asking.input_required(box["model"]) or result
    return result


async def generate_tool(current: Current, ctx: Context, stage: str, tool: str, description: str | None,
                        workspace: str | None, answers: dict[str, Any] | None, *, domain_ref: str | None = None,
                        ) -> CallToolResult | InputRequiredResult:
    """LLM mode of generate_<stage>: agents write the stage (asking the user when needed)."""
    return await run_asking(
        current, ctx, tool, workspace, answers, {"description_chars": len(description or ""), "domain_ref": domain_ref},
        lambda rt, svc, progress, **kw: llm_ops.generate_stage(rt, stage, description, progress=progress,
                                                               services=svc, domain_ref=domain_ref, **kw))


# --------------------------------------------------------------------------------------------
# tools

WorkspaceReq = Annotated[str, Field(description="workspace id from an earlier result", max_length=64)]
WorkspaceOpt = Annotated[str | None, Field(description="workspace id; omit for a new one", max_length=64)]
NLText = Annotated[str | None, Field(description="natural-language description", max_length=100_000)]
ResumeArg = Annotated[str | None, Field(description="from a needs_input result", max_length=64)]
AnswersArg = Annotated[
    dict[str, str | int | float | bool] | None,
    Field(description="{question id: value} for a `needs_input` result"),
]


def _field(model: type[BaseModel], name: str) -> Any:
    """An MCP parameter declared by the agents' argument model (description and limits included)."""
    return Annotated[str, model.model_fields[name]]


_Fluent, _Action, _Objects = (ADAPTATION_REQUESTS[t][0] for t in ADAPTATION_TOOLS)


def register(mcp, current: Current) -> None:
    """Add the LLM-mode tools to ``mcp`` (an MCPServer built by ``build_server``)."""

    def adapt(tool: str, workspace: str, arguments: dict[str, str], ctx: Context):
        return run_asking(
            current, ctx, tool, workspace, None, {k: v[:200] for k, v in arguments.items()},
            lambda rt, svc, progress, workspace, **kw: llm_ops.request_change(
                rt, tool, workspace, arguments, progress=progress, services=svc, **kw))

    @mcp.tool(annotations=_LLM_WRITE, title="Request a missing or incorrect fluent (Domain Generator)")
    async def missing_or_incorrect_fluent(
        ctx: Context, workspace: WorkspaceReq, fluent_name: _field(_Fluent, "fluent_name"),
        fluent_description: _field(_Fluent, "fluent_description"),
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Domain Generator (LLM) to add or fix a fluent: a new domain version (reason, diff;
        the existing later stages regenerated) or a rejection with a reason. Needs an LLM backend
        (else edit the domain with generate_domain(code=...))."""
        return await adapt("missing_or_incorrect_fluent", workspace,
                           {"fluent_name": fluent_name, "fluent_description": fluent_description}, ctx)

    @mcp.tool(annotations=_LLM_WRITE, title="Request an action modification (Domain Generator)")
    async def action_modification(
        ctx: Context, workspace: WorkspaceReq, action_name: _field(_Action, "action_name"),
        change_description: _field(_Action, "change_description"),
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Domain Generator (LLM) to change an action (preconditions, effects, parameters): a
        new domain version (later stages regenerated) or a rejection with a reason. Needs an LLM."""
        return await adapt("action_modification", workspace,
                           {"action_name": action_name, "change_description": change_description}, ctx)

    @mcp.tool(annotations=_LLM_WRITE, title="Request missing objects (Initial State Generator)")
    async def missing_objects(
        ctx: Context, workspace: WorkspaceReq, object_type: _field(_Objects, "object_type"),
        object_description: _field(_Objects, "object_description"),
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Initial State Generator (LLM) to add objects the goal needs: a new initial-state
        version (the goal regenerated) or a rejection with a reason. Needs an LLM."""
        return await adapt("missing_objects", workspace,
                           {"object_type": object_type, "object_description": object_description}, ctx)

    @mcp.tool(annotations=_LLM_WRITE, title="Plan a task from natural language")
    async def plan_task(
        ctx: Context,
        domain_description: NLText = None,
        initial_state_description: NLText = None,
        goal_description: NLText = None,
        workspace: WorkspaceOpt = None,
        answers: AnswersArg = None,
        resume: ResumeArg = None,
        domain_ref: DomainRefArg = None,
    ) -> Annotated[CallToolResult, PlanTaskResult]:
        """Natural-language domain, initial state and goal -> the agents formulate the UP model
        (adapting the domain, asking the user for missing facts), solve it and validate the plan.
        On `needs_input`, call again with the workspace and `answers`. Full code: `resources`.
        Needs an LLM backend (else generate_* with `code`, then solve)."""
        token = resume
        return await run_asking(
            current, ctx, "plan_task", workspace, answers,
            {"domain_chars": len(domain_description or ""), "init_chars": len(initial_state_description or ""),
             "goal_chars": len(goal_description or ""), "domain_ref": domain_ref},
            lambda rt, svc, progress, resume=None, **kw: llm_ops.plan_task(
                rt, domain_description, initial_state_description, goal_description, progress=progress, services=svc,
                resume=resume or token, domain_ref=domain_ref, **kw))
