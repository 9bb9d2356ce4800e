"""Resumable conversations (issue 12): a change request whose target agent asks first is applied after
the answer; stale and foreign resume tokens are clear errors; a changed model discards the suspension."""

from __future__ import annotations

import pytest

from tapas_mcp.errors import TapasError
from tapas_mcp.llm import tool_reply
from tapas_mcp.ops import authoring, llm as llm_ops
from tapas_mcp.ops.llm.call import Call
from tapas_mcp.ops.models import NextCall
from tests.agents.conftest import Agents, ok, py
from tests.agents.scenarios import BW_INIT_NL, BW_NL
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

B4_INIT = BLOCKSWORLD_INIT + ('b4 = Object("b4", Block)\nproblem.add_object(b4)\n'
                              "problem.set_initial_value(ontable(b4), True)\nproblem.set_initial_value(clear(b4), True)\n")
WHERE = [{"id": "b4_place", "question": "Where does the fourth block b4 start?", "type": "string"}]


async def _bw_with_goal(rt, agents) -> str:
    agents.add("domain_generator", py(BLOCKSWORLD_DOMAIN))
    agents.add("initial_state_generator", py(BLOCKSWORLD_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\n"))
    agents.add("critic", ok(), ok(), ok())
    d = await llm_ops.generate_stage(rt, "domain", BW_NL)
    await llm_ops.generate_stage(rt, "initial_state", BW_INIT_NL, workspace=d.workspace)
    g = await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=d.workspace)
    assert g.accepted
    return d.workspace


async def _ask_first(rt, agents, ws):
    agents.add("initial_state_generator", tool_reply("ask_user", questions=WHERE, why="b4's place is not given"))
    res = await llm_ops.request_change(rt, "missing_objects", ws, {
        "object_type": "Block", "object_description": "a fourth block b4"})
    assert res.decision == "needs_input" and [q.id for q in res.questions] == ["b4_place"] and res.resume
    # the initial-state generator asks first (the server renders: "the ... asks first; ...")
    assert res.next == NextCall(call="answer_adapt", stage="initial_state", agent="initial_state_generator")
    assert res.next_step is None and res.adaptations == []
    assert rt.store.current_versions(ws) == {"domain": 1, "initial_state": 1, "goal": 1}
    return res


async def test_a_change_request_whose_target_asks_first_is_applied_after_the_answer(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _bw_with_goal(rt, agents)
    await _ask_first(rt, agents, ws)
    # the answer: the Initial State Generator continues the same conversation (the request is in it)
    agents.add("initial_state_generator", py(B4_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\nproblem.add_goal(on(b4, b2))\n"))
    agents.add("critic", ok(), ok())
    res = await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"b4_place": "on the table"})
    assert [(a.tool, a.requester, a.decision) for a in res.adaptations] == [("missing_objects", "client", "applied")]
    assert [o.stage for o in res.stages] == ["initial_state", "goal"] and res.accepted
    assert rt.store.current_versions(ws) == {"domain": 1, "initial_state": 2, "goal": 2}
    msgs = agents("initial_state_generator").requests[-1].messages
    assert "The client calls `missing_objects(object_type='Block'" in msgs[1].content
    assert msgs[-2].tool_calls[0].name == "ask_user" and "on the table" in msgs[-1].content
    assert [t.name for t in agents("initial_state_generator").requests[-1].tools] == [
        "ask_user", "record_assumption", "missing_or_incorrect_fluent", "action_modification", "reject_request"]
    hist = max((h for h in rt.store.history(ws) if h.kind == "initial_state"), key=lambda h: h.version)
    assert hist.author == "initial_state_generator" and hist.reason.startswith("client: missing_objects(")
    assert agents.remaining() == {} and llm_ops.load_memory(rt, ws).pending is None


async def test_the_adaptation_tool_itself_resumes_with_its_token_and_can_reject(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _bw_with_goal(rt, agents)
    first = await _ask_first(rt, agents, ws)
    agents.add("initial_state_generator", tool_reply("reject_request", reason="b4 is not needed for the goal"))
    res = await llm_ops.request_change(rt, "missing_objects", ws, {
        "object_type": "Block", "object_description": "a fourth block b4"},
        answers={"b4_place": "on the table"}, resume=first.resume)
    assert res.decision == "rejected" and "not needed" in res.reason and res.questions == []
    assert rt.store.current_versions(ws) == {"domain": 1, "initial_state": 1, "goal": 1}
    # the token is spent: using it again is a clear error
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"b4_place": "x"}, resume=first.resume)
    assert err.value.code == "invalid_input" and "stale" in err.value.hint


async def test_a_foreign_token_is_refused_and_a_changed_model_discards_the_suspension(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _bw_with_goal(rt, agents)
    first = await _ask_first(rt, agents, ws)
    other = rt.store.create().id
    with pytest.raises(TapasError) as err:
        await llm_ops.plan_task(rt, None, None, None, workspace=other, answers={"b4_place": "x"}, resume=first.resume)
    assert err.value.code == "invalid_input" and "another workspace" in err.value.hint
    # someone commits a new initial state meanwhile: the suspended conversation no longer fits
    assert (await authoring.submit_stage(rt, "initial_state", B4_INIT, workspace=ws)).accepted
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"b4_place": "on the table"})
    assert err.value.code == "conflict" and "discarded" in err.value.message
    mem = llm_ops.load_memory(rt, ws)
    assert mem.pending is None and mem.facts["b4_place"] == "on the table"
    assert agents.remaining() == {}


async def test_two_calls_cannot_continue_the_same_conversations(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _bw_with_goal(rt, agents)
    await _ask_first(rt, agents, ws)
    late = Call(rt, ws, progress=None, elicit=None)  # loaded the pending work, not yet resumed
    agents.add("initial_state_generator", tool_reply("reject_request", reason="not needed"))
    res = await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"b4_place": "on the table"})
    assert [a.decision for a in res.adaptations] == ["rejected"]
    with pytest.raises(TapasError) as err:
        late.resume({"b4_place": "on the table"}, None)
    assert err.value.code == "invalid_input" and "already being answered" in err.value.message
    assert agents.remaining() == {}
