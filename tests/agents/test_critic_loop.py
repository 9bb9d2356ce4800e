"""Domain Generator: validation feedback, the critic loop (τ, iteration limit), backend errors."""

from __future__ import annotations

import pytest

from tapas_mcp.agents.critic import parse_verdict
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMUnavailable
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BROKEN_RUNTIME_DOMAIN, marked_line

pytestmark = pytest.mark.anyio

BW_NL = "Blocksworld: blocks on a table, a single robot hand picks up, puts down, stacks and unstacks blocks."


async def test_critic_accepts_at_tau_and_commits_with_author(rt, attach):
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)], critic=[ok(0.85)])
    rt = attach(agents, tau=0.8)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.accepted and res.status == "accepted" and res.mode == "llm"
    assert res.version == 1 and res.stages[0].critic_scores == [0.85] and res.stages[0].iterations == 1
    hist = rt.store.history(res.workspace)
    assert [(h.kind, h.author) for h in hist] == [("domain", "domain_generator")]
    assert {a.name for a in res.summary.actions} == {"pickup", "putdown", "stack", "unstack"}
    # accounting: one generator call and one critic call
    assert res.llm_usage.calls == 2 and set(res.llm_usage.agents) == {"domain_generator", "critic"}
    assert res.llm_usage.total_tokens > 0
    # the system prompt is data with the generic example in it, never an in-domain one
    system = agents("domain_generator").requests[0].messages[0].content
    assert "robot_delivery" in system and "Domain Generator" in system and "{{" not in system
    assert "blocksworld" not in system.lower()
    # short-term context and the description are kept in the workspace state
    mem = llm_ops.load_memory(rt, res.workspace)
    assert mem.descriptions["domain"] == BW_NL and any("committed domain v1" in e for e in mem.events)


async def test_critic_below_tau_refines_then_accepts(rt, attach):
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN.replace("handempty", "hand_empty")),
                                      py(BLOCKSWORLD_DOMAIN)],
                    critic=[ok(0.4, "the fluent should be called handempty"), ok(0.95)])
    rt = attach(agents)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.status == "accepted" and res.stages[0].critic_scores == [0.4, 0.95]
    # the critic's feedback reached the generator
    second = agents("domain_generator").requests[1].messages[-1].content
    assert "σ=0.40" in second and "should be called handempty" in second
    assert "handempty" in rt.store.artifact(res.workspace, "domain").text


async def test_iteration_limit_proceeds_with_latest_and_says_so(rt, attach):
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)] * 2, critic=[ok(0.3), ok(0.5)])
    rt = attach(agents, max_iterations=2)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.accepted and res.status == "accepted_below_threshold"
    assert res.stages[0].critic_scores == [0.3, 0.5] and res.version == 1
    assert any("iteration limit 2 reached" in n for n in res.notes)
    assert agents.remaining() == {}


async def test_invalid_code_is_fed_back_and_fixed(rt, attach):
    agents = Agents(domain_generator=["I think the domain is simple.", py(BROKEN_RUNTIME_DOMAIN), py(BLOCKSWORLD_DOMAIN)],
                    critic=[ok()])
    rt = attach(agents)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.status == "accepted" and res.stages[0].fix_rounds == 2
    reqs = agents("domain_generator").requests
    assert "no ```python code block" in reqs[1].messages[-1].content
    feedback = reqs[2].messages[-1].content
    assert "failed the checks" in feedback and f"line {marked_line(BROKEN_RUNTIME_DOMAIN)}" in feedback
    # only the valid code was committed, and the critic saw only valid code
    assert rt.store.current_versions(res.workspace) == {"domain": 1}
    assert agents.calls("critic") == 1


async def test_invalid_code_after_fix_budget_commits_nothing(rt, attach):
    agents = Agents(domain_generator=[py(BROKEN_RUNTIME_DOMAIN)] * 2)
    rt = attach(agents, max_fix_attempts=2)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert not res.accepted and res.status == "invalid" and res.issues
    assert res.workspace is None and not res.created_workspace and agents.calls("critic") == 0


async def test_backend_error_mid_loop_keeps_last_committed_version(rt, attach):
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)], critic=[ok()])
    rt = attach(agents)
    first = await llm_ops.generate_stage(rt, "domain", BW_NL)
    ws = first.workspace
    changed = BLOCKSWORLD_DOMAIN.replace('Problem("blocksworld")', 'Problem("bw2")')
    agents.add("domain_generator", py(changed))
    agents.add("critic", ok(0.2, "not good"))
    agents.add("domain_generator", LLMUnavailable("provider down (503)"))
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "domain", BW_NL + " Rename the problem.", workspace=ws)
    assert err.value.code == "llm_unavailable"
    assert err.value.details["versions"] == {"domain": 1} and err.value.details["llm_usage"]["errors"] == 1
    art = rt.store.artifact(ws, "domain")
    assert art.version == 1 and art.text == BLOCKSWORLD_DOMAIN


def test_parse_verdict_variants():
    assert parse_verdict('```json\n{"score": 0.7, "feedback": "x"}\n```').score == 0.7
    assert parse_verdict('Score: {"score": 3, "feedback": ""}').score == 1.0
    bad = parse_verdict("looks fine to me")
    assert bad.score == 0.0 and not bad.parsed


async def test_no_backend_configured_is_a_structured_error(rt, attach):
    rt = attach(None)
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert err.value.code == "llm_not_configured" and "code" in (err.value.hint or "")
