"""MCP tool ``translate_plan`` and resource ``tapas://workspaces/{id}/instructions`` (plan abstraction).

``register(mcp, current)`` adds both; ``current()`` is the server's runtime (its ``llm`` services
are the translator's backend). The tool is a thin adapter over
:func:`tapas_mcp.ops.translate_ops.translate_plan`: the shared ``run_llm_tool`` gives it the
concurrency limit, keep-alive progress, structured errors and the workspace call log.
"""

from __future__ import annotations

from typing import Annotated, Any

from mcp.server.mcpserver import Context
from mcp.server.mcpserver.exceptions import ResourceError
from mcp_types import CallToolResult, ToolAnnotations
from pydantic import Field

from tapas_mcp.errors import TapasError
from tapas_mcp.ops import translate_ops
from tapas_mcp.ops.translate_ops import TranslatePlanResult
from tapas_mcp.server.tools_agents import Current, make_sampling_bridge, run_llm_tool

__all__ = ["TOOL_NAMES", "register"]

TOOL_NAMES = ("translate_plan",)

# It writes nothing the client sees except a cache of the texts in the workspace state; the LLM (if
# any) is the open world.
_TRANSLATE = ToolAnnotations(read_only_hint=True, destructive_hint=False, idempotent_hint=True, open_world_hint=True)

WorkspaceReq = Annotated[str, Field(description="workspace id from an earlier result", max_length=64)]
PlanIdArg = Annotated[int | None, Field(description="a plan id from a solve result; omit for the workspace's latest plan",
                                        ge=1)]
UseLLMArg = Annotated[bool | None, Field(
    description="true: the translator LLM writes the texts (the template, with a warning, if it is not configured "
                "or fails); false: the deterministic template; omit: the LLM when one is configured")]


def register(mcp: Any, current: Current) -> None:
    """Add the ``translate_plan`` tool and the ``instructions`` resource to ``mcp``."""

    @mcp.tool(annotations=_TRANSLATE, title="Translate a plan into natural-language instructions")
    async def translate_plan(
        ctx: Context,
        workspace: WorkspaceReq,
        plan_id: PlanIdArg = None,
        use_llm: UseLLMArg = None,
    ) -> Annotated[CallToolResult, TranslatePlanResult]:
        """Turn the workspace's solved plan into numbered natural-language instructions, one per step,
        leaving out parameters only the planner needs (heights, levels, counters): `move(pos-0-1,
        pos-0-2, h0)` -> "Move from position pos-0-1 to position pos-0-2.". Written by the translator
        LLM when one is configured (its reply is checked: one text per step, object names kept), else
        by a deterministic template; `source` says which and `warnings` why. Cached per plan (repeated
        calls and execute_plan reuse it); also readable as tapas://workspaces/{id}/instructions."""
        return await run_llm_tool(
            current, ctx, "translate_plan", workspace, {"plan_id": plan_id, "use_llm": use_llm},
            lambda rt, services, progress: translate_ops.translate_plan(
                rt, workspace, plan_id=plan_id, use_llm=use_llm, progress=progress, services=services,
                sampling_bridge=make_sampling_bridge(ctx)))

    @mcp.resource("tapas://workspaces/{workspace}/instructions", name="instructions", mime_type="text/markdown",
                  description="the latest plan as numbered natural-language instructions (Markdown)")
    async def read_instructions(workspace: str) -> str:
        try:
            return translate_ops.instructions_markdown(current(), workspace)
        except TapasError as exc:
            raise ResourceError(exc.message) from None
