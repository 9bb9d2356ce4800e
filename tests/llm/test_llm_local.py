"""Scripted and sampling backends, JSON-in-text tool parsing, usage accounting, models."""

from __future__ import annotations

import asyncio
import threading

import pytest
from pydantic import ValidationError

from tapas_mcp.llm import (
    LLMBackend,
    LLMBadResponse,
    LLMRequest,
    LLMResponse,
    LLMScriptExhausted,
    LLMTimeout,
    LLMUnavailable,
    Message,
    MeteredBackend,
    SamplingBackend,
    SamplingRequest,
    SamplingResult,
    ScriptedBackend,
    ToolCall,
    ToolSpec,
    Usage,
    UsageMeter,
    parse_tool_reply,
    render_tool_prompt,
    tool_call,
    tool_reply,
)
from tapas_mcp.llm.http import parse_retry_after

TOOLS = [
    ToolSpec(name="action_modification", description="Change an action.", parameters={"type": "object", "properties": {"action_name": {"type": "string"}}}),
    ToolSpec(name="missing_objects", description="Add objects."),
]


def req(text="q", agent="goal_generator", **kw):
    return LLMRequest(messages=[Message.system("sys"), Message.user(text)], metadata={"agent": agent}, **kw)


# -- models -----------------------------------------------------------------------------------


def test_request_validation():
    with pytest.raises(ValidationError):
        LLMRequest(messages=[])
    with pytest.raises(ValidationError):
        LLMRequest(messages=[Message.user("x")], tools=TOOLS, tool_choice="nope")
    with pytest.raises(ValidationError):
        LLMRequest(messages=[Message.user("x")], tool_choice="required")
    with pytest.raises(ValidationError):
        Message(role="tool", content="x")  # no tool_call_id
    with pytest.raises(ValidationError):
        Message(role="user", tool_calls=[ToolCall(id="1", name="a")])
    r = LLMRequest(messages=[Message.user("x")], tools=TOOLS, tool_choice="missing_objects", metadata={"agent": "critic"})
    assert r.agent == "critic" and r.temperature is None
    assert LLMRequest.model_validate_json(r.model_dump_json()) == r


def test_retry_after_parsing():
    assert parse_retry_after({"retry-after": "2"}) == 2.0
    assert parse_retry_after({"retry-after": "0.5"}) == 0.5
    assert parse_retry_after({"retry-after-ms": "1500", "retry-after": "9"}) == 1.5
    assert parse_retry_after({"retry-after": "Wed, 21 Oct 2015 07:28:00 GMT"}, now=1445412470.0) == pytest.approx(10.0)
    assert parse_retry_after({"retry-after": "Wed, 21 Oct 2015 07:28:00 GMT"}) == 0.0  # in the past
    assert parse_retry_after({"retry-after": "soon"}) is None
    assert parse_retry_after({}) is None


# -- JSON-in-text tools -----------------------------------------------------------------------


def test_parse_fenced_tool_call():
    text = 'Let me fix stack.\n```json\n{"tool": "action_modification", "arguments": {"action_name": "stack"}}\n```\n'
    rest, calls = parse_tool_reply(text, TOOLS)
    assert rest == "Let me fix stack."
    assert [(c.name, c.arguments) for c in calls] == [("action_modification", {"action_name": "stack"})]
    assert calls[0].id.startswith("call_")


def test_parse_list_bare_and_plain_blocks():
    _, calls = parse_tool_reply('```\n[{"tool": "missing_objects", "arguments": {}}, {"tool": "action_modification", "arguments": "{\\"action_name\\": \\"move\\"}"}]\n```', TOOLS)
    assert [c.name for c in calls] == ["missing_objects", "action_modification"]
    assert calls[1].arguments == {"action_name": "move"}
    rest, calls = parse_tool_reply('{"tool": "missing_objects", "arguments": {"object_type": "ball"}}', TOOLS)
    assert rest == "" and calls[0].arguments == {"object_type": "ball"}
    data = 'Here is the score:\n```json\n{"score": 0.8}\n```'
    assert parse_tool_reply(data, TOOLS) == (data, [])
    assert parse_tool_reply("just text", TOOLS) == ("just text", [])


def test_parse_bad_tool_replies():
    with pytest.raises(LLMBadResponse, match="unknown tool"):
        parse_tool_reply('```json\n{"tool": "rm_rf", "arguments": {}}\n```', TOOLS)
    with pytest.raises(LLMBadResponse, match="max_tokens"):
        parse_tool_reply('```json\n{"tool": "missing_objects", "arguments": {"object_ty', TOOLS, truncated=True)
    with pytest.raises(LLMBadResponse, match="malformed"):
        parse_tool_reply('```json\n{"tool": "missing_objects", "arguments": {,}}\n```', TOOLS)
    with pytest.raises(LLMBadResponse, match="JSON object"):
        parse_tool_reply('```json\n{"tool": "missing_objects", "arguments": [1]}\n```', TOOLS)


def test_render_tool_prompt():
    p = render_tool_prompt(TOOLS, "action_modification")
    assert "action_modification" in p and "missing_objects" in p and '"tool"' in p and "MUST call the tool `action_modification`" in p
    assert "Do not call" in render_tool_prompt(TOOLS, "none")


# -- scripted ---------------------------------------------------------------------------------


def test_scripted_replies_record_requests_and_exhaust():
    err = LLMUnavailable("backend down mid-loop")
    s = ScriptedBackend(
        [
            "plain",
            tool_reply("missing_objects", text="need one", object_type="block"),
            [tool_call("action_modification", action_name="stack"), {"name": "missing_objects", "arguments": {}}],
            LLMResponse(text="full", usage=Usage(input_tokens=7, output_tokens=3)),
            err,
        ]
    )
    assert isinstance(s, LLMBackend) and s.remaining == 5
    r1 = s.complete(req("one"))
    assert r1.text == "plain" and r1.provider == "scripted" and r1.usage.estimated and r1.usage.input_tokens > 0
    r2 = s.complete(req("two", tools=TOOLS))
    assert r2.text == "need one" and r2.tool_calls[0].arguments == {"object_type": "block"} and r2.finish_reason == "tool_calls"
    r3 = s.complete(req("three"))
    assert [c.name for c in r3.tool_calls] == ["action_modification", "missing_objects"]
    r4 = s.complete(req("four"))
    assert (r4.usage.input_tokens, r4.usage.output_tokens, r4.usage.estimated) == (7, 3, False)
    with pytest.raises(LLMUnavailable):
        s.complete(req("five"))
    with pytest.raises(LLMScriptExhausted) as ei:
        s.complete(req("six", agent="critic"))
    assert ei.value.code == "llm_script_exhausted" and "5" in ei.value.message and "critic" in ei.value.message and "six" in ei.value.message
    assert [r.messages[-1].content for r in s.requests] == ["one", "two", "three", "four", "five", "six"]


def test_scripted_function_like_function_model():
    def fn(request: LLMRequest):
        last = request.messages[-1]
        if last.role == "tool":
            return f"got {last.content}"
        return tool_call("missing_objects", _id="c1", object_type="ball")

    s = ScriptedBackend(fn)
    r = s.complete(req(tools=TOOLS))
    assert r.tool_calls[0].id == "c1"
    follow = LLMRequest(messages=[Message.user("q"), r.to_message(), Message.tool_result("c1", "ok", name="missing_objects")], tools=TOOLS)
    assert s.complete(follow).text == "got ok"
    assert s.calls == 2 and s.remaining is None


@pytest.mark.anyio
async def test_scripted_async_and_async_function():
    async def fn(request):
        await asyncio.sleep(0)
        return "async reply"

    assert (await ScriptedBackend(fn).acomplete(req())).text == "async reply"
    assert (await ScriptedBackend(["x"]).acomplete(req())).text == "x"


# -- sampling ---------------------------------------------------------------------------------


@pytest.mark.anyio
async def test_sampling_adapter_text_tools():
    seen: list[SamplingRequest] = []

    async def bridge(sreq: SamplingRequest):
        seen.append(sreq)
        return SamplingResult(text='```json\n{"tool": "missing_objects", "arguments": {"object_type": "block"}}\n```', model="client-model", stop_reason="endTurn")

    b = SamplingBackend(bridge, model_hint="claude", default_max_tokens=500)
    history = [Message.system("sys"), Message.user("u"), Message.assistant("", [ToolCall(id="c0", name="missing_objects")]), Message.tool_result("c0", "done")]
    resp = await b.acomplete(LLMRequest(messages=history, tools=TOOLS, metadata={"agent": "goal_generator"}))
    s = seen[0]
    assert s.system_prompt.startswith("sys") and "missing_objects" in s.system_prompt
    assert [m.role for m in s.messages] == ["user", "assistant", "user"]
    assert s.max_tokens == 500 and s.temperature == 0.0 and s.model_hint == "claude" and s.metadata == {"agent": "goal_generator"}
    assert resp.provider == "sampling" and resp.model == "client-model"
    assert resp.tool_calls[0].arguments == {"object_type": "block"} and resp.finish_reason == "tool_calls"
    assert resp.usage.estimated and resp.usage.input_tokens > 0


@pytest.mark.anyio
async def test_sampling_errors():
    async def refuse(sreq):
        raise RuntimeError("client does not support sampling")

    with pytest.raises(LLMUnavailable, match="sampling failed"):
        await SamplingBackend(refuse).acomplete(req())

    async def hang(sreq):
        await asyncio.sleep(10)

    with pytest.raises(LLMTimeout):
        await SamplingBackend(hang, timeout_s=0.1).acomplete(req())


def test_sampling_sync_paths():
    async def bridge(sreq):
        return "plain text"

    assert SamplingBackend(bridge).complete(req()).text == "plain text"  # no loop: asyncio.run

    loop = asyncio.new_event_loop()
    t = threading.Thread(target=loop.run_forever, daemon=True)
    t.start()
    try:
        b = SamplingBackend(bridge, loop=loop)
        assert b.complete(req()).text == "plain text"  # from a worker thread onto the session loop
    finally:
        loop.call_soon_threadsafe(loop.stop)
        t.join(2)
        loop.close()


# -- usage ------------------------------------------------------------------------------------


def test_usage_meter_per_agent_and_since():
    meter = UsageMeter()
    s = ScriptedBackend(
        [
            LLMResponse(text="a", usage=Usage(input_tokens=10, output_tokens=2), latency_s=0.5),
            LLMResponse(text="b", usage=Usage(input_tokens=5, output_tokens=1), latency_s=0.25),
            LLMUnavailable("down"),
            LLMResponse(text="c", usage=Usage(input_tokens=1, output_tokens=1), latency_s=0.1),
        ]
    )
    b = MeteredBackend(s, meter, agent="fallback_agent")
    b.complete(req(agent="domain_generator"))
    before = meter.snapshot()
    b.complete(req(agent="critic"))
    with pytest.raises(LLMUnavailable):
        b.complete(req(agent="critic"))
    b.complete(LLMRequest(messages=[Message.user("no agent")]))
    snap = meter.snapshot()
    assert (snap.calls, snap.errors, snap.input_tokens, snap.output_tokens) == (4, 1, 16, 4)
    assert snap.agents["domain_generator"].input_tokens == 10
    assert snap.agents["critic"].calls == 2 and snap.agents["critic"].errors == 1
    assert snap.agents["fallback_agent"].calls == 1
    d = snap.since(before)
    assert (d.calls, d.input_tokens, d.output_tokens) == (3, 6, 2) and "domain_generator" not in d.agents
    assert snap.model_dump(mode="json")["agents"]["critic"]["output_tokens"] == 1


def test_usage_meter_thread_safe():
    meter = UsageMeter()
    resp = LLMResponse(text="x", usage=Usage(input_tokens=3, output_tokens=2), latency_s=0.001)

    def work(i):
        for _ in range(500):
            meter.record(f"agent{i % 3}", resp)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    snap = meter.snapshot()
    assert snap.calls == 4000 and snap.input_tokens == 12000 and snap.output_tokens == 8000
    assert sum(a.calls for a in snap.agents.values()) == 4000


def test_parse_ignores_code_blocks_in_other_languages():
    text = 'Domain code:\n```python\nproblem.add_object(Object("tool", Item))  # "tool": not JSON\n```\nDone.'
    assert parse_tool_reply(text, TOOLS) == (text, [])
    mixed = text + '\n```json\n{"tool": "missing_objects", "arguments": {"object_type": "tool"}}\n```'
    rest, calls = parse_tool_reply(mixed, TOOLS)
    assert rest == text and calls[0].arguments == {"object_type": "tool"}


def test_every_backend_satisfies_the_protocol():
    from tapas_mcp.llm import AnthropicBackend, AzureOpenAIBackend, OpenAIChatBackend

    async def bridge(sreq):
        return "x"

    backends = [
        OpenAIChatBackend(model="m", api_key="sk-abcdefghijklmnopqrstuvwxyz"),
        AzureOpenAIBackend(model="d", base_url="https://r.openai.azure.com", api_key="sk-abcdefghijklmnopqrstuvwxyz"),
        AnthropicBackend(model="c", api_key="sk-abcdefghijklmnopqrstuvwxyz"),
        SamplingBackend(bridge),
        ScriptedBackend([]),
        MeteredBackend(ScriptedBackend([]), UsageMeter()),
    ]
    for b in backends:
        assert isinstance(b, LLMBackend), b
        assert "abcdefghijklmnop" not in repr(b)


def test_backoff_is_exponential_jittered_and_capped():
    import random

    from tapas_mcp.llm import RetryPolicy

    pol = RetryPolicy(base_delay_s=1.0, max_delay_s=5.0, jitter=0.5)
    rng = random.Random(7)
    for _ in range(50):
        assert 0.5 <= pol.backoff(0, rng) <= 1.0
        assert 1.0 <= pol.backoff(1, rng) <= 2.0
        assert 2.5 <= pol.backoff(5, rng) <= 5.0  # capped at max_delay_s
    assert len({round(pol.backoff(2, rng), 6) for _ in range(20)}) > 1  # jitter varies
