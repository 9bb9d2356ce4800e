"""The one turn loop (agents/turns.py): tool dispatch, argument validation, stop, suspension,
metadata of every request, cancellation. Scripted replies test the mechanics only."""

from __future__ import annotations

import anyio
import pytest
from pydantic import BaseModel, Field

from tapas_mcp.agents.turns import CONTINUE, AgentLLM, Tool, ToolResult, Toolbox, Transcript, ask, converse, tool_spec
from tapas_mcp.llm import Message, ScriptedBackend, tool_reply

pytestmark = pytest.mark.anyio


class Add(BaseModel):
    """Add two numbers."""

    a: int = Field(description="first")
    b: int = 0


class Done(BaseModel):
    """End the conversation."""

    summary: str = ""


class Suspend(Exception):
    pass


def _box(log: list) -> Toolbox:
    async def add(args: Add) -> str:
        log.append((args.a, args.b))
        return str(args.a + args.b)

    async def done(args: Done) -> ToolResult:
        return ToolResult("bye", stop=True, value=("done", args.summary))

    return Toolbox.of([Tool("add", Add, add), Tool("done", Done, done)])


def _llm(replies, agent="tester") -> tuple[AgentLLM, ScriptedBackend]:
    backend = ScriptedBackend(replies)
    return AgentLLM(backend, agent, workspace="ws1", max_tokens=77), backend


@pytest.mark.parametrize("anyio_backend", ["asyncio"])
def test_spec_is_derived_once_from_the_model(anyio_backend):
    spec = tool_spec("add", Add)
    assert spec is tool_spec("add", Add)  # cached
    assert spec.description == "Add two numbers."
    assert spec.parameters["required"] == ["a"]
    assert spec.parameters["properties"]["a"] == {"type": "integer", "description": "first"}
    assert Tool("add", Add, None).spec is spec  # type: ignore[arg-type]


async def test_tools_run_in_order_and_a_stop_ends_the_loop():
    log: list = []
    llm, backend = _llm([
        {"text": "", "tool_calls": [{"name": "add", "arguments": {"a": 1, "b": 2}},
                                    {"name": "add", "arguments": {"a": 5}}]},
        tool_reply("done", summary="three and five"),
    ])
    t = Transcript(messages=[Message.user("go")])
    out = await converse(llm, Message.system("sys"), t, _box(log), on_reply=pytest.fail)
    assert out == ("done", "three and five")
    assert log == [(1, 2), (5, 0)]
    results = [m for m in t.messages if m.role == "tool"]
    assert [m.content for m in results] == ["3", "5", "bye"]
    assert t.turns == 2 and t.pending == []
    req = backend.requests[1]
    assert req.metadata == {"agent": "tester", "workspace": "ws1"} and req.max_tokens == 77
    assert [x.name for x in req.tools] == ["add", "done"] and req.tool_choice == "auto"
    assert req.messages[0].role == "system"


async def test_unknown_tools_and_bad_arguments_are_answered_as_errors():
    log: list = []
    llm, _ = _llm([
        {"text": "", "tool_calls": [{"name": "nope", "arguments": {}}, {"name": "add", "arguments": {"b": 1}},
                                    {"name": "add", "arguments": {"a": "x"}}]},
        "final text",
    ])
    t = Transcript(messages=[Message.user("go")])

    async def reply(resp):
        return resp.text

    out = await converse(llm, Message.system("sys"), t, _box(log), on_reply=reply)
    assert out == "final text" and log == []
    errs = [m for m in t.messages if m.role == "tool"]
    assert all(m.is_error for m in errs)
    assert "unknown tool 'nope'; available: add, done" in errs[0].content
    assert errs[1].content == "add needs the argument(s) a"
    assert errs[2].content.startswith("add: invalid arguments: a:")


async def test_on_reply_feedback_continues_the_same_conversation():
    llm, backend = _llm(["bad", "good"])
    seen = []

    async def reply(resp):
        seen.append(resp.text)
        if resp.text == "bad":
            t.messages.append(Message.user("try again"))
            return CONTINUE
        return "ok"

    t = Transcript(messages=[Message.user("go")])
    assert await converse(llm, Message.system("s"), t, None, on_reply=reply) == "ok"
    assert seen == ["bad", "good"]
    assert [m.content for m in backend.requests[1].messages] == ["s", "go", "bad", "try again"]
    assert backend.requests[1].tools == [] and backend.requests[1].tool_choice is None


async def test_a_raising_handler_leaves_its_call_pending_and_the_loop_continues_later():
    answers: list = []

    async def question(args: Done) -> str:
        if not answers:
            raise Suspend()
        return answers.pop()

    box = Toolbox.of([Tool("question", Done, question)])
    llm, backend = _llm([tool_reply("question", summary="colour?"), "the end"])
    t = Transcript(messages=[Message.user("go")])

    async def reply(resp):
        return resp.text

    with pytest.raises(Suspend):
        await converse(llm, Message.system("s"), t, box, on_reply=reply)
    assert [c.name for c in t.pending] == ["question"]
    stored = Transcript.model_validate_json(t.model_dump_json())  # it survives storage
    answers.append("red")
    assert await converse(llm, Message.system("s"), stored, box, on_reply=reply) == "the end"
    assert backend.calls == 2  # the question was not asked again
    last = backend.requests[1].messages
    assert last[-1].role == "tool" and last[-1].content == "red" and last[-2].tool_calls[0].name == "question"


async def test_after_tools_can_end_the_loop():
    log: list = []
    llm, backend = _llm([tool_reply("add", a=1)] * 5)

    async def budget():
        return "spent" if t.turns >= 2 else CONTINUE

    t = Transcript(messages=[Message.user("go")])
    assert await converse(llm, Message.system("s"), t, _box(log), on_reply=pytest.fail, after_tools=budget) == "spent"
    assert backend.calls == 2


async def test_ask_is_one_json_request():
    llm, backend = _llm(['{"score": 1}'], agent="critic")
    out = await ask(llm, "rubric", "review this", lambda text: text.upper())
    assert out == '{"SCORE": 1}'
    req = backend.requests[0]
    assert req.response_format == "json" and req.metadata["agent"] == "critic" and len(req.messages) == 2


async def test_cancelling_the_task_cancels_the_llm_call():
    started = anyio.Event()

    class Slow:
        provider, model = "slow", "slow"

        async def acomplete(self, request):
            started.set()
            await anyio.sleep(60)

    llm = AgentLLM(Slow(), "slow")  # type: ignore[arg-type]
    with anyio.move_on_after(5) as scope:
        async with anyio.create_task_group() as tg:
            tg.start_soon(ask, llm, "s", "u", str)
            await started.wait()
            tg.cancel_scope.cancel()
    assert not scope.cancelled_caught  # cancelled promptly, not by the 5 s guard


async def test_a_tool_not_offered_answers_but_is_not_listed():
    async def refuse(args: Done) -> ToolResult:
        return ToolResult("not available here: do it yourself", is_error=True)

    box = Toolbox.of([*_box([]).tools.values(), Tool("ask", Done, refuse, offered=False)])
    assert box.names == ["add", "done"] and [s.name for s in box.specs] == ["add", "done"]
    llm, backend = _llm([{"text": "", "tool_calls": [{"name": "ask", "arguments": {}},
                                                     {"name": "nope", "arguments": {}}]}, "end"])
    t = Transcript(messages=[Message.user("go")])

    async def reply(resp):
        return resp.text

    assert await converse(llm, Message.system("s"), t, box, on_reply=reply) == "end"
    refused, unknown = [m for m in t.messages if m.role == "tool"]
    assert refused.is_error and refused.content == "not available here: do it yourself"
    assert unknown.content == "unknown tool 'nope'; available: add, done"
    assert [x.name for x in backend.requests[0].tools] == ["add", "done"]
