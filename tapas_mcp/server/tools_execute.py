"""MCP tool ``execute_plan``: a workspace's solved plan executed in a skill world, closed loop.

Wire into the server with ``register(mcp, current)``: ``current()`` is the server's runtime (its
``llm`` services and its :class:`~tapas_mcp.world.WorldManager` ``worlds``; ``get_world_manager``
overrides the latter). The result is :class:`~tapas_mcp.ops.execution_ops.ExecutionResult`
as structured content, plus the storyboard PNG as image content; every step is a progress
notification. A goal that is not reached is a normal result (``status: failed`` / ``critical``);
only bad input and a world that cannot answer are ``isError: true``.
"""

from __future__ import annotations

import base64
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

from mcp.server.mcpserver import Context
from mcp_types import CallToolResult, ImageContent, ToolAnnotations
from pydantic import Field

from tapas_mcp.ops import execution_ops
from tapas_mcp.ops.execution_ops import MAX_ATTEMPTS, MAX_REPLANS, ExecutionResult
from tapas_mcp.ops.world_ops import WorldManager
from tapas_mcp.server.tools_agents import Current, run_llm_tool
from tapas_mcp.server.tools_world import BlocksArg, ScenarioArg, SeedArg, WorldArg

__all__ = ["register"]

log = logging.getLogger("tapas_mcp.server.execute")

_EXECUTE = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=False, open_world_hint=False)
MAX_IMAGE_BYTES = 4 * 1024 * 1024


def register(mcp: Any, current: Current, get_world_manager: Callable[[], WorldManager] | None = None) -> None:
    """Add ``execute_plan`` to ``mcp`` (an ``MCPServer``)."""

    @mcp.tool(annotations=_EXECUTE, title="Execute a workspace's plan in a skill world")
    async def execute_plan(
        ctx: Context,
        workspace: Annotated[str, Field(description="workspace id with a solved plan (from solve or plan_task)",
                                        max_length=64)],
        world: WorldArg,
        scenario: ScenarioArg = None,
        seed: SeedArg = 0,
        blocks: BlocksArg = None,
        max_replans: Annotated[int, Field(
            description="re-plannings from the observed world state allowed (after a failed step or a validator "
                        "retry)", ge=0, le=MAX_REPLANS)] = 2,
        max_attempts: Annotated[int, Field(description="validator rounds (executions of the plan)", ge=1,
                                           le=MAX_ATTEMPTS)] = 2,
        use_llm: Annotated[bool | None, Field(
            description="executor/validator/translator LLM: omit = when configured; false = deterministic skill "
                        "mapping and fact check only; true = require an LLM")] = None,
        image: Annotated[bool, Field(description="return the storyboard PNG as image content")] = True,
    ) -> Annotated[CallToolResult, ExecutionResult]:
        """Execute the workspace's latest solved plan in a pybullet skill world (reset to the scenario
        and seed first). The Action Executor grounds each instruction of the plan in the world's skills
        (a deterministic mapper first, the LLM (ReAct) only for guesses and failed skills; names and
        arguments may differ from the domain's); a failed step re-plans from the observed facts; the
        Validator checks the goal against facts computed from geometry (an LLM judges only what the
        world cannot observe): end, retry with feedback, or critical. Returns the step log (skills,
        results, error codes, grounded_by), re-plannings, verdict, final facts, side effects (changes
        the goal did not ask for), metrics and a storyboard image (also
        tapas://workspaces/{id}/storyboard.png)."""
        def work(rt, services, progress):
            request = execution_ops.ExecutionRequest(
                workspace=workspace, world=world, scenario=scenario, seed=seed,
                options={"blocks": blocks} if blocks else None, max_replans=max_replans,
                max_attempts=max_attempts, use_llm=use_llm)
            return execution_ops.execute_plan(rt, request, worlds=get_world_manager() if get_world_manager else None,
                                              progress=progress, services=services)

        result = await run_llm_tool(current, ctx, "execute_plan", workspace,
                                    {"world": world, "scenario": scenario, "seed": seed, "blocks": len(blocks or []),
                                     "max_replans": max_replans,
                                     "max_attempts": max_attempts, "use_llm": use_llm}, work)
        if image and not result.is_error:
            path = (result.structured_content or {}).get("storyboard_path")
            try:
                png = Path(path).read_bytes() if path else b""
            except OSError:
                png = b""
            if png and len(png) <= MAX_IMAGE_BYTES:
                result.content.append(ImageContent(type="image", data=base64.b64encode(png).decode("ascii"),
                                                   mime_type="image/png"))
        return result
