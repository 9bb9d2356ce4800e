"""MCP tools of LLM mode: the adaptation tools, ``plan_task``, and :func:`llm_generate` (the LLM
path of generate_domain / generate_initial_state / generate_goal, called by ``app.py``).

``register(mcp, current)`` adds the tools ``missing_or_incorrect_fluent``, ``action_modification``,
``missing_objects`` and ``plan_task``; ``current()`` is the server's
:class:`~tapas_mcp.ops.runtime.Runtime` (built in the lifespan; its ``llm`` services are the
backends; tests inject them with ``build_server(settings, llm=LLMServices(factory))``).

Questions to the user: MCP elicitation (push style, works on handshake-era connections whose client
declared the elicitation capability); otherwise (no capability, ``NoBackChannelError`` on
2026-07-28 connections, declined) the result is ``needs_input`` with the questions, stored in the
workspace state, and a follow-up call with ``answers`` resumes.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Awaitable, Callable
from typing import Annotated, Any

from mcp.server.mcpserver import Context
from mcp.shared.exceptions import MCPDeprecationWarning
from mcp_types import (
    CallToolResult,
    ModelHint,
    ModelPreferences,
    SamplingMessage,
    TextContent,
    ToolAnnotations,
)
from pydantic import BaseModel, Field, create_model

from tapas_mcp.agents.models import Question
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMUnavailable, SamplingRequest, SamplingResult
from tapas_mcp.ops import llm_ops
from tapas_mcp.ops.llm_ops import AdaptationResult, LLMAuthoringResult, PlanTaskResult
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.server._adapter import Progress, fail, progress_for, run_tool

__all__ = ["register", "llm_generate", "make_elicitor", "make_sampling_bridge", "run_llm_tool", "TOOL_NAMES",
           "AnswersArg", "Current"]

log = logging.getLogger("tapas_mcp.server.agents")

TOOL_NAMES = ("missing_or_incorrect_fluent", "action_modification", "missing_objects", "plan_task")

#: the server's runtime (raises ``TapasError`` when the server is not running)
Current = Callable[[], Runtime]

_LLM_WRITE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=True)


# --------------------------------------------------------------------------------------------
# plumbing


_PY_TYPES = {"string": str, "number": float, "integer": int, "boolean": bool}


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
        names = {q.id: (q.id if not q.id.startswith("_") else "q" + q.id) for q in questions}
        fields = {names[q.id]: (_PY_TYPES[q.type], Field(title=q.question, description=q.question)) for q in questions}
        model: type[BaseModel] = create_model("TapasQuestions", **fields)  # type: ignore[call-overload]
        text = message.strip() + "\n" + "\n".join(f"- {q.question}" for q in questions)
        try:
            result = await ctx.elicit(text, model)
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
# the LLM path of generate_* (called by app.py)


async def llm_generate(ctx: Context | None, rt: Runtime, stage: str, description: str | None,
                       workspace: str | None, answers: dict[str, Any] | None = None,
                       progress: Progress | None = None) -> LLMAuthoringResult:
    """LLM mode of generate_<stage>: agents write the stage (asking the user when needed).

    Raises :class:`TapasError` (``llm_not_configured`` without a backend; LLM errors with
    ``details.llm_usage``); the caller turns it into a structured tool error.
    """
    return await llm_ops.generate_stage(rt, stage, description, workspace=workspace, answers=answers,
                                        progress=progress or progress_for(ctx), elicit=make_elicitor(ctx),
                                        sampling_bridge=make_sampling_bridge(ctx))


# --------------------------------------------------------------------------------------------
# tools

WorkspaceReq = Annotated[str, Field(description="workspace id from an earlier result", max_length=64)]
WorkspaceOpt = Annotated[str | None, Field(description="workspace id; omit to create a new workspace", max_length=64)]
Text = Annotated[str, Field(description="the change needed, in natural language", min_length=1, max_length=4000)]
NLText = Annotated[str | None, Field(description="natural-language description", max_length=100_000)]
AnswersArg = Annotated[
    dict[str, str | int | float | bool] | None,
    Field(description="answers to the questions of a `needs_input` result: {question id: value}"),
]


def register(mcp, current: Current) -> None:
    """Add the LLM-mode tools to ``mcp`` (an MCPServer built by ``build_server``)."""

    def adapt(tool: str, workspace: str, arguments: dict[str, str], ctx: Context):
        return run_llm_tool(
            current, ctx, tool, workspace, {k: v[:200] for k, v in arguments.items()},
            lambda rt, svc, progress: llm_ops.request_change(rt, tool, workspace, arguments, progress=progress,
                                                   elicit=make_elicitor(ctx), services=svc,
                                                   sampling_bridge=make_sampling_bridge(ctx)),
        )

    @mcp.tool(annotations=_LLM_WRITE, title="Request a missing or incorrect fluent (Domain Generator)")
    async def missing_or_incorrect_fluent(
        ctx: Context, workspace: WorkspaceReq,
        fluent_name: Annotated[str, Field(min_length=1, max_length=200, description="e.g. 'color'")],
        fluent_description: Text,
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Domain Generator (LLM) to add or fix a fluent. It applies the change (a new domain
        version with reason and diff; the existing initial state and goal are then regenerated against
        it) or rejects a false positive with a reason. Needs a configured LLM backend; in
        client-authored mode edit the domain code with generate_domain(code=...) instead."""
        return await adapt("missing_or_incorrect_fluent", workspace,
                           {"fluent_name": fluent_name, "fluent_description": fluent_description}, ctx)

    @mcp.tool(annotations=_LLM_WRITE, title="Request an action modification (Domain Generator)")
    async def action_modification(
        ctx: Context, workspace: WorkspaceReq,
        action_name: Annotated[str, Field(min_length=1, max_length=200, description="e.g. 'stack'")],
        change_description: Text,
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Domain Generator (LLM) to change an action (preconditions, effects, parameters).
        Applied as a new domain version (reason, diff; later stages regenerated) or rejected with a
        reason. Needs a configured LLM backend."""
        return await adapt("action_modification", workspace,
                           {"action_name": action_name, "change_description": change_description}, ctx)

    @mcp.tool(annotations=_LLM_WRITE, title="Request missing objects (Initial State Generator)")
    async def missing_objects(
        ctx: Context, workspace: WorkspaceReq,
        object_type: Annotated[str, Field(min_length=1, max_length=200, description="a type of the domain")],
        object_description: Text,
    ) -> Annotated[CallToolResult, AdaptationResult]:
        """Ask the Initial State Generator (LLM) to add objects the goal needs. Applied as a new
        initial-state version (the goal is then regenerated) or rejected with a reason. Needs a
        configured LLM backend."""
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
    ) -> Annotated[CallToolResult, PlanTaskResult]:
        """Natural-language domain, initial state and goal -> the agents formulate the UP model
        (adapting the domain when the goal needs it, asking the user for missing facts), then the
        problem is solved and the plan validated. When the result is `needs_input`, call again with
        the same workspace and `answers`. Full code: the resources in `resources`. Needs a
        configured LLM backend (else use generate_* with `code`, then solve)."""
        return await run_llm_tool(
            current, ctx, "plan_task", workspace,
            {"domain_chars": len(domain_description or ""), "init_chars": len(initial_state_description or ""),
             "goal_chars": len(goal_description or ""), "answers": sorted(answers or {})},
            lambda rt, svc, progress: llm_ops.plan_task(rt, domain_description, initial_state_description,
                                                        goal_description, workspace=workspace, answers=answers,
                                                        progress=progress, elicit=make_elicitor(ctx), services=svc,
                                                        sampling_bridge=make_sampling_bridge(ctx)),
        )
