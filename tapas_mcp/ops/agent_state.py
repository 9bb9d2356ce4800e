"""The read side of what the agents keep in a workspace: their short-term context and the model's
code and versions.

Kept apart from :mod:`tapas_mcp.ops.llm` so that the modules below it (the shared-domain
review in :mod:`tapas_mcp.ops.domain_ops`, plan translation) read it without importing the agents'
entry points, which import them back. :class:`tapas_mcp.ops.llm.port.OpsWorkspace` extends
:class:`WorkspaceReader` with building, committing, recall and simulation.
"""

from __future__ import annotations

from typing import Any

from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.errors import InvalidInput
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.state import read_state
from tapas_mcp.results import Stage

__all__ = ["load_memory", "WorkspaceReader"]


def load_memory(rt: Runtime, ws: str) -> AgentMemory:
    """The workspace's short-term agent context (empty when none)."""
    return read_state(rt.store, ws).memory()


class WorkspaceReader:
    """:class:`~tapas_mcp.agents.models.ModelWorkspace` that reads a workspace and changes nothing
    (what a shared-domain review needs: the critic reads, it never builds, commits, recalls or
    simulates)."""

    def __init__(self, rt: Runtime, workspace: str) -> None:
        self.rt = rt
        self.id = workspace

    def code(self, stage: Stage) -> str | None:
        art = self.rt.store.artifact(self.id, stage.value)
        return art.text if art is not None else None

    def versions(self) -> dict[str, int]:
        return self.rt.store.current_versions(self.id)

    def version(self, stage: Stage) -> int | None:
        return self.versions().get(stage.value)

    async def _read_only(self, *_: Any, **__: Any) -> Any:
        raise InvalidInput("this view of the workspace reads it; it does not change it")

    check = commit = recall = simulate = _read_only
