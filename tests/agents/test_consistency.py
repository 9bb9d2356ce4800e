"""Defects of issue 12 that lose work: the best valid answer, versioned state writes, commits that
check the upstream versions they were built against (scripted LLM, real store and sandbox)."""

from __future__ import annotations

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend
from tapas_mcp.ops import authoring, llm as llm_ops, planning_ops
from tapas_mcp.planning import api
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BROKEN_RUNTIME_DOMAIN

pytestmark = pytest.mark.anyio

BW_NL = "Blocksworld: blocks on a table, one robot hand picks up, puts down, stacks and unstacks blocks."


async def test_a_later_revision_that_fails_to_build_keeps_the_best_valid_answer(rt, attach):
    # iteration 1 builds and scores σ<τ; iteration 2's revision never builds
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)] + [py(BROKEN_RUNTIME_DOMAIN)] * 2,
                    critic=[ok(0.5, "rename the problem")])
    rt = attach(agents, max_fix_attempts=2)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.accepted and res.status == "accepted_below_threshold", res
    assert res.version == 1 and rt.store.artifact(res.workspace, "domain").text == BLOCKSWORLD_DOMAIN
    assert res.stages[0].critic_scores == [0.5]
    assert any("best valid answer" in n for n in res.notes)
    assert agents.remaining() == {}


async def test_iteration_limit_uses_the_best_scored_answer(rt, attach):
    worse = BLOCKSWORLD_DOMAIN.replace('Problem("blocksworld")', 'Problem("bw_worse")')
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN), py(worse)], critic=[ok(0.7), ok(0.4)])
    rt = attach(agents, max_iterations=2)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.status == "accepted_below_threshold" and res.stages[0].critic_scores == [0.7, 0.4]
    assert rt.store.artifact(res.workspace, "domain").text == BLOCKSWORLD_DOMAIN


async def test_memory_write_keeps_a_concurrent_writers_state(rt, attach):
    ws = rt.store.create().id

    def concurrent_then_code(req: LLMRequest) -> LLMResponse:
        # another call writes the state while this one runs (a fact and another key)
        st = rt.store.get_state(ws)
        rt.store.set_state(ws, {**st.state, "translations": {"1": {"source": "llm"}},
                                "agents": {"facts": {"colour_b1": "red"}}}, base_version=st.version)
        return LLMResponse(text=py(BLOCKSWORLD_DOMAIN))

    agents = Agents(critic=[ok()])
    agents.backends["domain_generator"] = ScriptedBackend(concurrent_then_code)
    rt = attach(agents)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL, workspace=ws)
    assert res.accepted
    state = rt.store.get_state(ws).state
    assert state["translations"] == {"1": {"source": "llm"}}
    mem = llm_ops.load_memory(rt, ws)
    assert mem.facts == {"colour_b1": "red"}  # the concurrent answer is not lost
    assert mem.descriptions["domain"] == BW_NL and any("committed domain v1" in e for e in mem.events)


async def test_commit_rebuilds_when_an_upstream_stage_changed_meanwhile(rt, monkeypatch):
    ws = (await authoring.submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    assert (await authoring.submit_stage(rt, "initial_state", BLOCKSWORLD_INIT, workspace=ws)).accepted
    renamed = BLOCKSWORLD_DOMAIN.replace('Problem("blocksworld")', 'Problem("bw2")')
    real = api.build_model
    seen: list[tuple[str, str]] = []

    async def racing_build(pool, settings, parts, stage):
        seen.append((stage, next(p.code for p in parts if p.stage == "domain")))
        build = await real(pool, settings, parts, stage)
        if len(seen) == 1:  # a concurrent call commits a new domain while the goal is being built
            rt.store.commit(ws, "domain", renamed, author="other", reason="concurrent")
        return build

    monkeypatch.setattr(api, "build_model", racing_build)
    res = await authoring.submit_stage(rt, "goal", "problem.add_goal(on(b2, b3))\n", workspace=ws)
    assert res.accepted
    assert [s for s, _ in seen] == ["goal", "goal"] and seen[1][1] == renamed  # rebuilt against domain v2
    current = rt.store.current_versions(ws)
    assert current == {"domain": 2, "initial_state": 1, "goal": 1}
    assert rt.store.latest_build(ws).sources == current  # the goal was built with the current domain
    monkeypatch.setattr(api, "build_model", real)
    solved = await planning_ops.solve(rt, workspace=ws)
    assert solved.source_versions == current and solved.result.status == "solved"


async def test_commit_refuses_a_stale_upstream(rt):
    ws = (await authoring.submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    from tapas_mcp.errors import Conflict

    with pytest.raises(Conflict) as err:
        rt.store.commit(ws, "initial_state", BLOCKSWORLD_INIT, requires={"domain": 0})
    assert err.value.details["current"] == {"domain": 1} and "rebuild" in err.value.hint
    assert "initial_state" not in rt.store.current_versions(ws)
