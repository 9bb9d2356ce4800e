"""The agents' short-term context of a workspace, as the store keeps it (read side).

Kept apart from :mod:`tapas_mcp.ops.llm_ops` so that the modules below it (the shared-domain
review in :mod:`tapas_mcp.ops.domain_ops`, plan translation) read it without importing the agents'
entry points, which import them back.
"""

from __future__ import annotations

from tapas_mcp.agents.session import STATE_KEY, AgentMemory
from tapas_mcp.ops.runtime import Runtime

__all__ = ["load_memory"]


def load_memory(rt: Runtime, ws: str) -> AgentMemory:
    """The workspace's short-term agent context (empty when none)."""
    raw = rt.store.get_state(ws).state.get(STATE_KEY)
    return AgentMemory.model_validate(raw) if isinstance(raw, dict) else AgentMemory()
