"""LLM mode: a call that creates its workspace keeps it only when something was accepted into it or
a question waits for an answer; otherwise the result says ``workspace: null`` and the store holds
nothing new (scripted agents; the replies test the bookkeeping, not model capability)."""

from __future__ import annotations

import pytest

from tapas_mcp.errors import TapasError
from tapas_mcp.llm import LLMUnavailable, tool_reply
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.agents.test_ask_policy import COLOUR_Q, ROBOT_DOMAIN, TASK
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BROKEN_RUNTIME_DOMAIN

pytestmark = pytest.mark.anyio

BW_NL = "Blocksworld: blocks on a table, a single robot hand picks up, puts down, stacks and unstacks blocks."


def _ids(rt) -> set[str]:
    return {w.id for w in rt.store.list(limit=1000)}


async def test_a_rejected_first_generation_keeps_no_workspace(rt, attach):
    rt = attach(Agents(domain_generator=[py(BROKEN_RUNTIME_DOMAIN)] * 2), max_fix_attempts=2)
    before = _ids(rt)
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.status == "invalid" and not res.accepted and res.issues
    assert res.workspace is None and res.created_workspace is False and res.resources == []
    assert _ids(rt) == before


async def test_a_stage_without_its_upstream_keeps_no_workspace(rt, attach):
    rt = attach(Agents())
    before = _ids(rt)
    res = await llm_ops.generate_stage(rt, "goal", "b1 on b2")
    assert res.status == "not_run" and res.workspace is None and not res.created_workspace
    assert _ids(rt) == before


async def test_a_provider_error_on_a_new_workspace_leaves_none_and_names_none(rt, attach):
    rt = attach(Agents(domain_generator=[LLMUnavailable("provider down (503)")]))
    before = _ids(rt)
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert err.value.code == "llm_unavailable"
    assert "workspace" not in err.value.details and err.value.details["created_workspace"] is False
    assert _ids(rt) == before


async def test_an_accepted_generation_and_a_question_keep_their_workspace(rt, attach):
    rt = attach(Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)], critic=[ok()]))
    res = await llm_ops.generate_stage(rt, "domain", BW_NL)
    assert res.accepted and res.created_workspace and rt.store.current_versions(res.workspace) == {"domain": 1}

    rt = attach(Agents(domain_generator=[py(ROBOT_DOMAIN)], critic=[ok()] * 3,
                       initial_state_generator=[tool_reply("ask_user", questions=COLOUR_Q, why="not given")]))
    asked = await llm_ops.plan_task(rt, *TASK)
    assert asked.status == "needs_input" and asked.created_workspace and asked.resume
    assert rt.store.exists(asked.workspace) and rt.store.current_versions(asked.workspace) == {"domain": 1}


async def test_plan_task_whose_first_stage_fails_keeps_no_workspace_but_one_with_a_domain_stays(rt, attach):
    rt = attach(Agents(domain_generator=[py(BROKEN_RUNTIME_DOMAIN)] * 2), max_fix_attempts=2)
    before = _ids(rt)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "invalid" and res.workspace is None and not res.created_workspace and res.versions == {}
    assert _ids(rt) == before

    rt = attach(Agents(domain_generator=[py(ROBOT_DOMAIN)], critic=[ok()] * 3,
                       initial_state_generator=[py(BROKEN_RUNTIME_DOMAIN)] * 2), max_fix_attempts=2)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "invalid" and res.created_workspace and res.versions == {"domain": 1}
    assert rt.store.exists(res.workspace)
