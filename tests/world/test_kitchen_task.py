"""Execution that is cheap and checked (issue 15), end to end in the real worlds: the paper's
kitchen task as a generated model states it (resources/demo/kitchen_task: ``walk(from, to)``,
``on_surface``, ``is_heated``, ``door_open``) and the demo's colour tower (UP code), each run with a
scripted LLM that counts calls (any unexpected call raises: the scripts are empty or nearly so).

Scripted replies stand in for an LLM: they test when the LLM is asked, never what a model answers.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.ops import execution_ops, planning_ops
from tapas_mcp.ops.execution_ops import ExecutionRequest
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.ops.runtime import Runtime

pytestmark = pytest.mark.anyio

ROOT = Path(__file__).resolve().parents[2]
KITCHEN = ROOT / "resources" / "demo" / "kitchen_task"
DEMO = ROOT / "resources" / "demo" / "colour_tower"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def counting(rt, validator: list | None = None) -> tuple[dict[str, ScriptedBackend], LLMServices]:
    """Scripted LLMs per agent; the executor's script is empty (a call would raise)."""
    backends = {"executor": ScriptedBackend([], model="scripted-executor"),
                "validator": ScriptedBackend(list(validator or []), model="scripted-validator"),
                "translator": ScriptedBackend([], model="scripted-translator")}  # -> the template translation
    return backends, LLMServices(lambda agent: backends[agent], env={})


async def kitchen_workspace(rt) -> str:
    out = await planning_ops.solve(rt, domain_pddl=(KITCHEN / "domain.pddl").read_text(encoding="utf-8"),
                                   problem_pddl=(KITCHEN / "problem.pddl").read_text(encoding="utf-8"))
    assert out.result.status == "solved", out.result
    return out.workspace


async def demo_workspace(rt) -> str:
    ws = rt.store.create("demo tower").id
    for stage in ("domain", "initial_state", "goal"):
        rt.store.commit(ws, stage, (DEMO / f"{stage}.py").read_text(encoding="utf-8"), author="client")
    out = await planning_ops.solve(rt, workspace=ws)
    assert out.result.status == "solved", out.result
    return ws


async def test_kitchen_task_grounds_deterministically_with_an_llm_configured(rt, wm):
    ws = await kitchen_workspace(rt)
    backends, services = counting(rt)  # the validator's script is empty too: every goal atom is observable
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False), worlds=wm, services=services)
    assert res.status == "success", res.message
    assert res.mapper == "llm" and len(res.steps) >= 18
    assert all(s.status == "done" and s.grounded_by == "deterministic" for s in res.steps), [
        (s.step, s.grounded_by, s.error) for s in res.steps]
    assert backends["executor"].calls == 0 and backends["validator"].calls == 0
    assert res.metrics.llm_calls_per_step <= 0.3
    assert res.metrics.grounded_by == {"deterministic": len(res.steps)}
    assert {"(on pie table)", "(on salmon table)", "(heated salmon)"} <= set(res.final_facts)


async def test_demo_tower_grounds_deterministically_with_an_llm_configured(rt, wm):
    from tapas_mcp.cli.demo import DEMO_BLOCKS

    ws = await demo_workspace(rt)
    backends, services = counting(rt)
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="tabletop",
                                                                scenario="custom",
                                                                options={"blocks": DEMO_BLOCKS},
                                                                storyboard=False), worlds=wm, services=services)
    assert res.status == "success", res.message
    assert all(s.grounded_by == "deterministic" for s in res.steps) and backends["executor"].calls == 0
    assert res.metrics.llm_calls_per_step <= 0.3


async def test_kitchen_on_surface_goals_are_verified_from_geometry(rt, wm):
    ws = await kitchen_workspace(rt)
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False, use_llm=False), worlds=wm)
    assert res.status == "success", res.message
    by = {a.goal: a for a in res.goal.atoms}
    assert by["(on_surface pie kitchen_table)"].world_atom == "(on pie table)"
    assert by["(on_surface salmon kitchen_table)"].world_atom == "(on salmon table)"
    assert by["(is_heated salmon)"].world_atom == "(heated salmon)"
    assert all(a.judged_by == "geometry" and a.holds for a in res.goal.atoms)
    assert "name tokens" in by["(on_surface pie kitchen_table)"].mapping and res.goal.unverified == []
    # the model never closes the doors nor switches the microwave off: reported, not hidden
    kinds = {(c.kind, c.object) for c in res.side_effects}
    assert {("door_open", "fridge"), ("door_open", "microwave"), ("appliance_on", "microwave")} <= kinds, kinds
    assert not any(c.object in ("pie", "salmon") for c in res.side_effects)  # the goal moved them
    assert "the fridge's door was left open" in res.message


def _with_unobservable_goal() -> tuple[str, str]:
    """The kitchen model plus a goal the world has no geometry for: (fresh pie)."""
    domain = (KITCHEN / "domain.pddl").read_text(encoding="utf-8").replace(
        "(is_heated ?f - food))", "(is_heated ?f - food) (fresh ?f - food))")
    problem = (KITCHEN / "problem.pddl").read_text(encoding="utf-8").replace(
        "(hand_free))", "(hand_free) (fresh pie))").replace("(is_heated salmon))", "(is_heated salmon) (fresh pie))")
    assert "(fresh ?f" in domain and problem.count("(fresh pie)") == 2
    return domain, problem


async def test_a_goal_the_world_cannot_see_is_unverified_and_never_success(rt, wm):
    domain, problem = _with_unobservable_goal()
    out = await planning_ops.solve(rt, domain_pddl=domain, problem_pddl=problem)
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="kitchen",
                                                                seed=0, storyboard=False, use_llm=False),
                                                                worlds=wm)
    assert res.status == "partial" and "(fresh pie)" in res.message
    fresh = next(a for a in res.goal.atoms if a.goal == "(fresh pie)")
    assert fresh.judged_by == "unverified" and fresh.holds is None and fresh.world_atom is None
    assert res.goal.unverified == ["(fresh pie)"]
    # with an LLM: the validator is asked about that goal only; a reply that does not judge it leaves it unverified
    backends, services = counting(rt, validator=['{"verdict": "success", "feedback": "looks done"}'])
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="kitchen",
                                                                seed=0, storyboard=False), worlds=wm,
                                                                services=services)
    assert res.status == "partial" and backends["validator"].calls == 1 and backends["executor"].calls == 0
    assert "(fresh pie)" in backends["validator"].requests[0].messages[1].content
    # the LLM judges it: recorded as judged by the LLM; the observable goals were checked from geometry
    backends, services = counting(rt, validator=['{"verdict": "success", "unverified": {"(fresh pie)": true}}'])
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="kitchen",
                                                                seed=0, storyboard=False), worlds=wm,
                                                                services=services)
    assert res.status == "success", res.message
    judged = {a.goal: a.judged_by for a in res.goal.atoms}
    assert judged["(fresh pie)"] == "llm" and judged["(is_heated salmon)"] == "geometry"


async def test_replanning_reads_the_worlds_facts_in_the_models_words(rt, wm):
    """World facts map onto the model's own predicates (on -> on_surface, is_open -> door_open):
    re-planning from the state after the pie is served plans only the salmon."""
    from tapas_mcp.ops.replan import replan_from_facts

    ws = await kitchen_workspace(rt)
    facts = ["(handempty)", "(is_open fridge)", "(closed microwave)", "(inside salmon fridge)", "(near table)",
             "(on pie table)"]
    rp = await replan_from_facts(rt, ws, facts, world="kitchen")
    assert rp.status == "solved", rp.reason
    assert {"(on_surface pie kitchen_table)", "(door_open fridge)", "(inside salmon fridge)"} <= set(rp.init_atoms)
    assert "(door_closed fridge)" not in rp.init_atoms and "(on_surface pie kitchen_table)" in rp.init_atoms
    # the agent's place stays the model's (the executor walks where a skill needs it)
    assert rp.dropped_facts == ["(near table)"] and rp.kept_static == ["(agent_at counter)"]
    assert {"on_surface", "door_open", "door_closed", "hand_free"} <= set(rp.observed_predicates)
    assert not any(s.action == "take_out" and s.args[0] == "pie" for s in rp.steps)
    assert not any(s.action == "open_door" and s.args[0] == "fridge" for s in rp.steps)


def test_a_predicate_spelled_like_the_worlds_wins_over_a_token_match():
    from tapas_mcp.ops.replan import _model_vocabulary, _read_model

    domain = (KITCHEN / "domain.pddl").read_text(encoding="utf-8").replace(
        "(hand_free)", "(hand_free) (on ?f - food ?s - surface)")
    m = _read_model(domain, (KITCHEN / "problem.pddl").read_text(encoding="utf-8"), 1 << 20)
    vocab = _model_vocabulary(m, "kitchen")
    assert vocab["on"] == ["on"] and vocab["on-surface"] == ["on_surface"]
    assert _model_vocabulary(_read_model((KITCHEN / "domain.pddl").read_text(encoding="utf-8"),
                                         (KITCHEN / "problem.pddl").read_text(encoding="utf-8"), 1 << 20),
                             "kitchen")["on"] == ["on_surface"]
