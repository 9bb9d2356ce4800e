"""MCP tools of the skill worlds: ``execute_skill``, ``get_world_state``, ``reset_world``, ``list_skills``.

Wire into the server with ``register(mcp, get_world_manager)``, where ``get_world_manager()``
returns the server's :class:`tapas_mcp.world.WorldManager` (one per server; its world processes
start lazily); the operations are :mod:`tapas_mcp.ops.world_ops`. A skill that fails in the world
(``success: false`` with an error code such as ``not_clear``) is a normal result the executor
reasons about; only a world that cannot answer (crash, timeout, unknown world or scenario, bad
arguments) is ``isError: true`` with a structured ``ToolError``. With ``image=true`` a 320x240 PNG
from the world camera is added as image content.
"""

from __future__ import annotations

import base64
import logging
from collections.abc import Callable
from typing import Annotated, Any, Literal

from mcp_types import CallToolResult, ImageContent, ToolAnnotations
from pydantic import BaseModel, Field

from tapas_mcp.ops import world_ops
from tapas_mcp.ops.world_ops import SkillArgValue, SkillLibrary, SkillResult, WorldManager, WorldState
from tapas_mcp.server._adapter import ok, run_in_thread

__all__ = ["register", "WorldArg", "ScenarioArg", "SeedArg", "BlocksArg"]

log = logging.getLogger("tapas_mcp.server.world")

WorldArg = Annotated[Literal["tabletop", "kitchen"], Field(
    description="tabletop (Franka Panda, blocks) or kitchen (fridge, microwave, salmon, pie)")]
ScenarioArg = Annotated[str | None, Field(
    description="tabletop: three_blocks, sizes, colours, stacked, hard, cramped, custom; kitchen: default, on_table; "
                "omit for the first", max_length=64)]
SeedArg = Annotated[int, Field(description="seed of the world's RNG (same seed, same episode)", ge=0, le=2**31 - 1)]
BlocksArg = Annotated[list[dict[str, Any]] | None, Field(
    description="scenario 'custom' only: blocks [{name, color, size (m), shape: cube|sphere, x, y, on: an earlier "
                "block}] (x, y from the seed when omitted; name them like the model's objects)", max_length=40)]
ImageArg = Annotated[bool, Field(description="also return a 320x240 PNG of the world camera")]

_READ_ONLY = ToolAnnotations(read_only_hint=True, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_ACT = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=False)
_RESET = ToolAnnotations(read_only_hint=False, destructive_hint=True, idempotent_hint=True, open_world_hint=False)


def _result(model: BaseModel, png: bytes | None) -> CallToolResult:
    result = ok(model)
    if png:
        result.content.append(
            ImageContent(type="image", data=base64.b64encode(png).decode("ascii"), mime_type="image/png"))
    return result


async def _run(tool: str, fn: Callable[[], tuple[BaseModel, bytes | None]]) -> CallToolResult:
    return await run_in_thread(tool, fn, lambda out: _result(*out))


def register(mcp: Any, get_world_manager: Callable[[], WorldManager]) -> None:
    """Add the world tools to ``mcp`` (an ``MCPServer``)."""

    @mcp.tool(annotations=_ACT, title="Execute one skill in a world")
    async def execute_skill(
        world: WorldArg,
        skill: Annotated[str, Field(description="skill name, e.g. pick, place, walk_to, open (see list_skills)",
                                    max_length=64)],
        args: Annotated[dict[str, SkillArgValue] | list[SkillArgValue] | None, Field(
            description="arguments by name ({'block': 'red', 'on': 'blue'}) or in order (['red', 'blue'])")] = None,
        image: ImageArg = False,
    ) -> Annotated[CallToolResult, SkillResult]:
        """Run one skill in the world: it checks its preconditions, acts physically, checks the
        outcome from geometry and returns success, an observation, an error code when it failed
        (not_clear, not_holding, unreachable, grasp_failed, place_unstable, collision, not_near,
        container_closed, unknown_object, bad_args, ...), side effects (other objects that moved),
        the world's facts as PDDL-like atoms and metrics (sim steps, wall time)."""
        return await _run("execute_skill", lambda: world_ops.execute_skill(get_world_manager(), world, skill, args,
                                                                           image=image))

    @mcp.tool(annotations=_READ_ONLY, title="Observe a world")
    async def get_world_state(world: WorldArg, image: ImageArg = False) -> Annotated[CallToolResult, WorldState]:
        """The world's facts (from geometry: on, on-table, clear, holding, is_open, inside, heated, ...),
        its objects with poses and sizes, and the sim steps since the last reset."""
        return await _run("get_world_state", lambda: world_ops.get_world_state(get_world_manager(), world, image=image))

    @mcp.tool(annotations=_RESET, title="Reset a world to a scenario")
    async def reset_world(
        world: WorldArg,
        scenario: ScenarioArg = None,
        seed: SeedArg = 0,
        blocks: BlocksArg = None,
        image: ImageArg = False,
    ) -> Annotated[CallToolResult, WorldState]:
        """Rebuild the world in a scenario with a seed; returns the initial state."""
        return await _run("reset_world", lambda: world_ops.reset_world(get_world_manager(), world, scenario, seed,
                                                                       blocks=blocks, image=image))

    @mcp.tool(annotations=_READ_ONLY, title="List the skills of a world")
    async def list_skills(world: WorldArg) -> Annotated[CallToolResult, SkillLibrary]:
        """Skill definitions of the world: name, typed parameters, a natural-language description,
        symbolic preconditions and effects, the error codes each can return; plus the scenarios."""
        return await _run("list_skills", lambda: world_ops.list_skills(get_world_manager(), world))
