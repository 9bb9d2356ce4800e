"""The ``next_step`` text a client reads: ops returns the next call as data (NextCall), the server
names the tool (server/next_step.py). The texts below are the ones clients read before the tool
names moved to the server; they must not change by accident."""

from __future__ import annotations

import pytest
from mcp import Client

from tapas_mcp.ops.models import AuthoringResult, NextCall
from tapas_mcp.server.next_step import next_step_text, with_next_step
from tests.server.conftest import data

pytestmark = pytest.mark.anyio

TEXTS = [
    (NextCall(call="write", stage="domain"),
     "write the initial state (objects and initial values) with generate_initial_state"),
    (NextCall(call="write", stage="initial_state"), "write the goal with generate_goal"),
    (NextCall(call="write", stage="goal"), "call solve to compute and validate a plan"),
    (NextCall(call="fix_downstream", stage="goal", after="initial_state"),
     "the goal code no longer fits this initial_state: fix it with generate_goal"),
    (NextCall(call="create_first", stage="domain"), "first create the domain (generate_domain)"),
    (NextCall(call="answer", stage="initial_state"),
     "answer the questions and call generate_initial_state again with `answers` ({id: value}) and the same workspace"),
    (NextCall(call="answer_adapt", stage="goal"),
     "the change was applied; answer the questions, then call plan_task (or generate_goal) with the workspace "
     "and `answers`"),
    (NextCall(call="answer_adapt", stage="initial_state", agent="initial_state_generator"),
     "the initial_state_generator asks first; the change is applied or rejected once you answer: call plan_task "
     "(or generate_initial_state) with the workspace and `answers`"),
    (NextCall(call="solve"), "call solve with the workspace"),
    (NextCall(call="answer_plan"), "answer the questions: call plan_task again with `answers` and the workspace"),
]


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.mark.parametrize(("nxt", "text"), TEXTS, ids=[f"{n.call}-{n.stage}-{n.agent}" for n, _ in TEXTS])
def test_each_next_call_reads_as_before(nxt, text):
    assert next_step_text(nxt) == text


def test_a_text_set_by_ops_is_kept_and_a_next_call_replaces_none():
    plain = AuthoringResult(workspace=None, stage="domain", mode="client_code", accepted=False,
                            next_step="fix the issues and submit the domain code again")
    assert with_next_step(plain) is plain
    pointed = AuthoringResult(workspace="w", stage="goal", mode="client_code", accepted=True).pointing(
        NextCall(call="write", stage="goal"))
    assert pointed.next_step is None and with_next_step(pointed).next_step == "call solve to compute and validate a plan"


async def test_the_client_reads_the_tool_named_next_step(server, demo_code):
    async with Client(server) as client:
        d = data(await client.call_tool("generate_domain", {"code": demo_code["domain"]}))
        assert d["accepted"], d
        assert d["next_step"] == "write the initial state (objects and initial values) with generate_initial_state"
        i = data(await client.call_tool("generate_initial_state", {"workspace": d["workspace"],
                                                                   "code": demo_code["initial_state"]}))
        assert i["next_step"] == "write the goal with generate_goal"
        bad = data(await client.call_tool("generate_goal", {"workspace": d["workspace"], "code": "problem = 1\n"}))
        assert bad["accepted"] is False and bad["next_step"] == "fix the issues and submit the goal code again"
