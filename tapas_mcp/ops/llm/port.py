"""The agents' port to the runtime: :class:`OpsWorkspace` (their
:class:`~tapas_mcp.agents.models.ModelWorkspace` over the store, the sandbox, memory and simulation),
opening a call's workspace, and saving the agents' memory into the workspace state."""

from __future__ import annotations

from typing import Any

import anyio

from tapas_mcp.agents.intent import Simulation
from tapas_mcp.agents.models import Commit, MemoryVerdict
from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.errors import InvalidInput
from tapas_mcp.memory.apply import apply_memories
from tapas_mcp.ops import domain_ops
from tapas_mcp.ops.agent_state import WorkspaceReader
from tapas_mcp.ops.authoring import snapshot, submit_stage
from tapas_mcp.ops.models import DomainUpdate
from tapas_mcp.ops.planning_ops import model_pddl
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.state import StoredState, update_state
from tapas_mcp.planning import api
from tapas_mcp.results import CodePart, ModelBuild, PlanStep, Stage

__all__ = ["OpsWorkspace", "open_workspace", "save_memory", "RECALL_FLOOR"]

#: recall floor when the LLM judges the candidates (the store's threshold applies without a judge)
RECALL_FLOOR = 0.15


class OpsWorkspace(WorkspaceReader):
    """:class:`~tapas_mcp.agents.models.ModelWorkspace` over a runtime's store, sandbox and memory."""

    def __init__(self, rt: Runtime, workspace: str) -> None:
        super().__init__(rt, workspace)
        self.shared: DomainUpdate | None = None  #: the last domain commit's effect on its shared domain
        self.services: Any = None  #: the call's LLM services (the shared-domain review is counted in its usage)

    async def check(self, stage: Stage, code: str) -> ModelBuild:
        parts, _ = snapshot(self.rt, self.id)
        ordered = [parts[s.value] for s in stage.upstream if s.value in parts]
        return await api.build_model(self.rt.pool, self.rt.settings, [*ordered, CodePart(stage=stage.value, code=code)],
                                     stage.value)

    async def commit(self, stage: Stage, code: str, *, author: str, reason: str) -> Commit:
        res = await submit_stage(self.rt, stage.value, code, workspace=self.id, reason=reason, author=author,
                                 services=self.services)
        if res.shared_domain is not None:
            self.shared = res.shared_domain
        return Commit(accepted=res.accepted, version=res.version, unchanged=res.unchanged, diff=res.diff,
                      issues=res.issues, note=res.next_step,
                      broken_downstream=next((d.stage for d in res.downstream if not d.ok), None))

    async def recall(self, task: str, agent: str, judge: Any = None) -> tuple[list[MemoryVerdict], str]:
        if agent not in self.rt.settings.memory.agents:
            return [], ""
        store = self.rt.memory_store()
        floor = min(store.threshold, RECALL_FLOOR) if judge is not None else None
        app = await anyio.to_thread.run_sync(
            lambda: apply_memories(task, store, judge, agent=agent, threshold=floor))
        verdicts = [MemoryVerdict(summary=d.summary, score=round(d.score, 3), applied=d.accepted, reason=d.reason)
                    for d in app.retrieved]
        if not app.accepted:
            return verdicts, ""
        block = app.instructions + ("\nThese come from earlier tasks: apply each one that concerns this task "
                                    "(add the goals or constraints it asks for) and ignore those that do not.\n")
        return verdicts, block

    async def simulate(self, plan: list[Any]) -> Simulation:
        _, d, p, _ = await model_pddl(self.rt, self.id)
        steps = [s if isinstance(s, PlanStep) else PlanStep.model_validate(s) for s in plan]
        raw = await api.simulate_plan(self.rt.pool, self.rt.settings, d, p, steps)
        return Simulation(initial=raw.get("initial") or [], final=raw["facts"], steps=raw.get("steps") or [],
                          truncated=bool(raw.get("truncated")))


def open_workspace(rt: Runtime, workspace: str | None, domain_ref: str | None, stage: str | None = None):
    """``(info, created, shared version or None)``: the call's workspace (``rt.store.ensure``), or a
    new one started from the shared domain ``domain_ref`` (see :func:`tapas_mcp.ops.domain_ops.new_workspace`)."""
    if domain_ref is not None and workspace is not None:  # a continuation (answers, an MRTR retry) of that start
        link = rt.store.domain_link(workspace)
        if link is not None and link.name == domain_ops.parse_ref(domain_ref)[0]:
            domain_ref = None
    if domain_ref is None:
        return (*rt.store.ensure(workspace), None)
    if workspace is not None or stage == "domain":
        raise InvalidInput("domain_ref starts a new workspace from a shared domain: "
                           + ("omit `workspace`" if workspace is not None else "generate its initial state or "
                              "call plan_task with it, not generate_domain"), details={"field": "domain_ref"})
    info, _, shared = domain_ops.new_workspace(rt, domain_ref)
    return info, True, shared




def save_memory(rt: Runtime, ws: str, memory: AgentMemory, base: AgentMemory) -> None:
    """Write ``memory`` (loaded as ``base``) under the state's version: a concurrent writer's
    changes to the other keys are kept, and its changes to the agents' memory are merged."""

    def change(state: StoredState) -> None:
        theirs = state.memory()
        state.agents = memory if theirs == base else memory.rebase(base, theirs)

    update_state(rt.store, ws, change)
