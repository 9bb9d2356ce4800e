"""ops.authoring in both modes: the next call a result points at (``next``, a NextCall the server
renders with the tool's name from one table, AFTER_STAGE) follows the stage order; a later stage
that breaks names the part to fix instead."""

from __future__ import annotations

import re

import pytest

from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.ops.authoring import submit_stage
from tapas_mcp.ops.models import NextCall
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.results import STAGES
from tapas_mcp.server.next_step import AFTER_STAGE, next_step_text
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_GOAL, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

CODE = dict(zip(STAGES, (BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)))


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def test_the_next_step_table_follows_the_stage_order():
    assert list(AFTER_STAGE) == list(STAGES)
    for stage, later in zip(STAGES, STAGES[1:]):
        assert f"generate_{later}" in AFTER_STAGE[stage]  # each stage points at the tool of the next
    assert "solve" in AFTER_STAGE[STAGES[-1]]


async def test_client_mode_names_the_next_stage_then_solve(rt):
    ws = None
    for stage in STAGES:
        res = await submit_stage(rt, stage, CODE[stage], workspace=ws)
        assert res.accepted, res.issues
        ws = res.workspace
        assert res.next == NextCall(call="write", stage=stage) and res.next_step is None  # the server names the tool
        assert next_step_text(res.next) == AFTER_STAGE[stage]
    # a domain whose fluent `on` is renamed: the initial state (which sets it) no longer builds, so
    # the next step is fixing that part, not the table's text
    renamed = re.sub(r"\bon\b", "on_top", BLOCKSWORLD_DOMAIN)
    broken = await submit_stage(rt, "domain", renamed, workspace=ws)
    assert broken.accepted and [(d.stage, d.ok) for d in broken.downstream] == [("initial_state", False)]
    assert broken.next == NextCall(call="fix_downstream", stage="initial_state", after="domain")
    assert next_step_text(broken.next) == "the initial_state code no longer fits this domain: fix it with generate_initial_state"


async def test_llm_mode_uses_the_same_next_step(rt):
    replies = {"domain_generator": [f"```python\n{BLOCKSWORLD_DOMAIN}\n```"],
               "critic": ['{"score": 0.95, "feedback": "ok"}']}
    import dataclasses

    llm = LLMServices(lambda agent: ScriptedBackend(list(replies.get(agent, [])), model=f"s-{agent}"),
                      options=rt.settings.agent, env={})
    res = await llm_ops.generate_stage(dataclasses.replace(rt, llm=llm, memory=None), "domain", "blocks on a table")
    assert res.accepted, res
    assert res.next == NextCall(call="write", stage="domain") and res.next_step is None
