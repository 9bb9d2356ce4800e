"""MCP tools of the shared domains: ``publish_domain`` and ``decide_domain_update`` (thin adapters
over :mod:`tapas_mcp.ops.domain_ops`; the versions are the resources ``tapas://domains`` and
``tapas://domains/{name}``, registered with the other resources in :mod:`tapas_mcp.server.app`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from mcp_types import CallToolResult, ToolAnnotations
from pydantic import Field

from tapas_mcp.ops import domain_ops
from tapas_mcp.ops.models import DomainUpdate
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server._adapter import run_tool

__all__ = ["register", "TOOL_NAMES", "DomainRefArg"]

TOOL_NAMES = ("publish_domain", "decide_domain_update")

#: the ``domain_ref`` parameter of the tools that can start a workspace from a shared domain
DomainRefArg = Annotated[str | None, Field(description="start from shared domain name[@N]",
                                           max_length=80)]
NameArg = Annotated[str, Field(description="shared-domain name", max_length=64)]

_WRITE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=False)


def register(mcp: Any, current: Callable[[], Runtime]) -> None:
    """Add the shared-domain tools to ``mcp``."""

    @mcp.tool(annotations=_WRITE, title="Publish a shared domain")
    async def publish_domain(
        workspace: Annotated[str, Field(description="workspace id", max_length=64)],
        name: NameArg,
        reason: Annotated[str | None, Field(description="kept with it", max_length=2000)] = None,
    ) -> Annotated[CallToolResult, DomainUpdate]:
        """The workspace's domain becomes version 1 of `name` (see tapas://domains/{name})."""

        async def run() -> DomainUpdate:
            return domain_ops.publish_domain(current(), workspace, name, reason)

        return await run_tool(current(), "publish_domain", workspace, {"name": name}, run, heavy=False)

    @mcp.tool(annotations=_WRITE, title="Decide a shared-domain proposal")
    async def decide_domain_update(
        name: NameArg,
        version: Annotated[int, Field(description="the proposed version", ge=1)],
        decision: Annotated[Literal["accept", "reject"], Field(description="accept or reject it")],
        reason: Annotated[str | None, Field(description="kept with it", max_length=2000)] = None,
    ) -> Annotated[CallToolResult, DomainUpdate]:
        """Accept (the other tasks' plans are checked again first) or reject a proposed version."""

        async def run() -> DomainUpdate:
            rt = current()
            if decision == "accept":
                return await domain_ops.accept_domain_update(rt, name, version)
            return domain_ops.reject_domain_update(rt, name, version, reason)

        return await run_tool(current(), "decide_domain_update", None, {"name": name, "version": version,
                                                                        "decision": decision}, run,
                              heavy=decision == "accept")
