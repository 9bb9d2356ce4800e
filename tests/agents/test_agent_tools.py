"""Every agent on the one turn loop (agents/turns.py): generator tools dispatched through the
Toolbox (bad arguments are tool errors and the conversation goes on), the Conversation is a
Transcript, the debugger's tool derived from its argument model, and cancelling plan_task cancels
the LLM call in flight. Scripted replies test the mechanics only."""

from __future__ import annotations

import json
from pathlib import Path

import anyio
import pytest

from tapas_mcp.agents.debugger import Failure, ProposeFix, propose_fix
from tapas_mcp.agents.models import Conversation
from tapas_mcp.agents.turns import AgentLLM, Transcript, tool_spec
from tapas_mcp.llm import ScriptedBackend, tool_reply
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.ops.authoring import submit_stage
from tapas_mcp.results import CodePart
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

EXAMPLES = Path(__file__).resolve().parents[2] / "resources" / "examples"
PARTS = [CodePart(stage=s, code=(EXAMPLES / f"{s}.py").read_text()) for s in ("domain", "initial_state", "goal")]
FIXED = PARTS[0].code + "\n# fixed\n"


async def test_an_ask_user_with_invalid_arguments_is_a_tool_error_and_the_conversation_goes_on(rt, attach):
    agents = Agents(initial_state_generator=[tool_reply("ask_user", questions=[], why="?"),
                                             tool_reply("missing_objects", object_type="Block"),
                                             py(BLOCKSWORLD_INIT)],
                    critic=[ok()])
    rt = attach(agents)
    ws = (await submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    res = await llm_ops.generate_stage(rt, "initial_state", "Three blocks b1, b2, b3 on the table.", workspace=ws)
    assert res.accepted and res.status == "accepted" and not res.questions
    reqs = agents("initial_state_generator").requests
    bad_ask, unknown = reqs[1].messages[-1], reqs[2].messages[-1]
    assert bad_ask.is_error and bad_ask.content.startswith("ask_user: invalid arguments: questions")
    # missing_objects is not the Initial State Generator's tool (it is the one serving it)
    assert unknown.is_error and "unknown tool 'missing_objects'" in unknown.content
    assert agents.remaining() == {}


async def test_a_request_with_missing_arguments_is_answered_with_their_names(rt, attach):
    agents = Agents(goal_generator=[tool_reply("missing_objects", object_type="Block"),
                                    py("problem.add_goal(on(b2, b3))\n")],
                    critic=[ok()])
    rt = attach(agents)
    ws = (await submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    await submit_stage(rt, "initial_state", BLOCKSWORLD_INIT, workspace=ws)
    res = await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=ws)
    assert res.accepted and res.adaptations == []  # nothing reached the Initial State Generator
    err = agents("goal_generator").requests[1].messages[-1]
    assert err.is_error and err.content == "missing_objects needs the argument(s) object_description"
    assert agents.calls("initial_state_generator") == 0


def test_a_conversation_is_a_stored_transcript():
    conv = Conversation(run=1, agent="goal_generator", stage="goal")
    assert isinstance(conv, Transcript)
    assert set(Transcript.model_fields) <= set(Conversation.model_fields)
    assert Conversation.model_validate_json(conv.model_dump_json()) == conv


async def test_the_debugger_tool_is_derived_from_its_argument_model():
    backend = ScriptedBackend([tool_reply("propose_fix", stage="domain", code=FIXED, rationale="a comment")])
    prop = await propose_fix(PARTS, Failure(note="x"), AgentLLM(backend, "debugger", "ws9"), None)
    assert prop.ok and prop.stage == "domain" and prop.rationale == "a comment"
    req = backend.requests[0]
    assert req.tools == [tool_spec("propose_fix", ProposeFix)] and req.tool_choice == "propose_fix"
    params = req.tools[0].parameters
    assert params["required"] == ["stage", "code", "rationale"]
    assert params["properties"]["stage"]["enum"] == ["domain", "initial_state", "goal"]
    assert req.metadata == {"agent": "debugger", "workspace": "ws9"}


async def test_the_debugger_takes_a_loose_call_or_a_json_text_in_one_llm_call():
    # a call outside the schema (no rationale, an unknown part) is still read, leniently, as before
    loose = ScriptedBackend([tool_reply("propose_fix", stage="everything", code=FIXED)])
    prop = await propose_fix(PARTS, Failure(note="x"), loose, None)
    assert prop.ok and prop.stage == "domain" and prop.rationale == "" and loose.calls == 1
    empty = ScriptedBackend([tool_reply("propose_fix", stage="domain", rationale="no code")])
    prop = await propose_fix(PARTS, Failure(note="x"), empty, None)
    assert not prop.ok and prop.error.code == "debugger_no_fix" and empty.calls == 1
    text = ScriptedBackend(["```json\n" + json.dumps({"stage": "domain", "code": FIXED, "rationale": "t"}) + "\n```"])
    prop = await propose_fix(PARTS, Failure(note="x"), text, None, agent="dbg")
    assert prop.ok and prop.rationale == "t" and text.requests[0].metadata["agent"] == "dbg"


class _Slow:
    provider, model = "slow", "slow"

    def __init__(self) -> None:
        self.started = anyio.Event()
        self.cancelled = False

    async def acomplete(self, request):
        self.started.set()
        try:
            await anyio.sleep(60)
        except anyio.get_cancelled_exc_class():
            self.cancelled = True
            raise


async def test_cancelling_plan_task_cancels_the_llm_call_in_flight(rt, attach):
    slow = _Slow()
    rt = attach(lambda agent: slow)
    with anyio.move_on_after(20) as guard:
        async with anyio.create_task_group() as tg:
            tg.start_soon(llm_ops.plan_task, rt, "Blocksworld.", "Three blocks.", "b2 on b3.")
            await slow.started.wait()
            tg.cancel_scope.cancel()
    assert slow.cancelled and not guard.cancelled_caught
