"""OpenAI-compatible backend against a local fake server speaking the chat-completions format."""

from __future__ import annotations

import json
import logging
import socket
import time

import pytest

from llm_fakes import SECRET, Reply, openai_error, openai_text, openai_tools
from tapas_mcp.errors import TapasError
from tapas_mcp.llm import (
    LLMAuthError,
    LLMBadRequest,
    LLMBadResponse,
    LLMModelNotFound,
    LLMRequest,
    LLMTimeout,
    LLMUnavailable,
    Message,
    OpenAIChatBackend,
    RetryPolicy,
    ToolCall,
    ToolSpec,
)

FAST = RetryPolicy(max_retries=3, base_delay_s=0.01, max_delay_s=0.05, max_total_wait_s=5)

FLUENT_TOOL = ToolSpec(
    name="missing_or_incorrect_fluent",
    description="Ask the domain generator to add or fix a fluent.",
    parameters={
        "type": "object",
        "properties": {"fluent_name": {"type": "string"}, "fluent_description": {"type": "string"}},
        "required": ["fluent_name", "fluent_description"],
    },
)


def backend(server, **kw) -> OpenAIChatBackend:
    kw.setdefault("retry", FAST)
    kw.setdefault("timeout_s", 5)
    return OpenAIChatBackend(base_url=server.url + "/v1", model="m1", api_key=SECRET, **kw)


def req(text: str = "hello", **kw) -> LLMRequest:
    return LLMRequest(messages=[Message.system("You are terse."), Message.user(text)], metadata={"agent": "domain_generator"}, **kw)


def assert_no_secret(exc: BaseException) -> None:
    assert isinstance(exc, TapasError)
    blob = str(exc) + repr(exc) + exc.to_info().model_dump_json() + json.dumps(exc.details, default=str)
    assert SECRET not in blob
    assert "SECRET-0123" not in blob


def test_plain_text_request_shape_and_usage(server):
    server.queue(openai_text("Hi there", prompt_tokens=11, completion_tokens=3))
    resp = backend(server).complete(req(max_tokens=64))
    (r,) = server.requests
    assert r.path == "/v1/chat/completions"
    assert r.headers["authorization"] == f"Bearer {SECRET}"
    assert r.headers["content-type"].startswith("application/json")
    assert r.body["model"] == "m1"
    assert r.body["temperature"] == 0.0
    assert r.body["max_tokens"] == 64
    assert r.body["stream"] is False
    assert r.body["messages"] == [{"role": "system", "content": "You are terse."}, {"role": "user", "content": "hello"}]
    assert "tools" not in r.body
    assert resp.text == "Hi there" and resp.tool_calls == []
    assert resp.finish_reason == "stop"
    assert (resp.usage.input_tokens, resp.usage.output_tokens, resp.usage.estimated) == (11, 3, False)
    assert resp.provider == "openai" and resp.model == "m1" and resp.raw_id == "chatcmpl-1"
    assert resp.latency_s > 0 and resp.attempts == 1


def test_configured_temperature_and_no_key(server):
    server.queue(openai_text("ok"), openai_text("ok"))
    b = OpenAIChatBackend(base_url=server.url + "/v1", model="m1", temperature=0.3, retry=FAST)
    b.complete(req())
    b.complete(req(temperature=0.9))
    assert server.requests[0].body["temperature"] == 0.3
    assert server.requests[1].body["temperature"] == 0.9
    assert "authorization" not in server.requests[0].headers
    assert "max_tokens" not in server.requests[0].body


@pytest.mark.anyio
async def test_native_tool_calls_async(server):
    server.queue(openai_tools([("call_a", FLUENT_TOOL.name, '{"fluent_name": "color", "fluent_description": "colour of a block"}')]))
    resp = await backend(server).acomplete(req("place blue on red", tools=[FLUENT_TOOL], tool_choice="required"))
    body = server.requests[0].body
    assert body["tools"] == [
        {"type": "function", "function": {"name": FLUENT_TOOL.name, "description": FLUENT_TOOL.description, "parameters": FLUENT_TOOL.parameters}}
    ]
    assert body["tool_choice"] == "required"
    assert resp.finish_reason == "tool_calls"
    assert resp.tool_calls == [
        ToolCall(id="call_a", name=FLUENT_TOOL.name, arguments={"fluent_name": "color", "fluent_description": "colour of a block"})
    ]
    assert resp.usage.input_tokens == 30 and resp.usage.output_tokens == 9


def test_named_tool_choice_and_tool_round_trip(server):
    server.queue(openai_text("done"))
    call = ToolCall(id="call_1", name=FLUENT_TOOL.name, arguments={"fluent_name": "color", "fluent_description": "x"})
    history = [
        Message.user("go"),
        Message.assistant("", [call]),
        Message.tool_result("call_1", "fluent added", name=FLUENT_TOOL.name),
    ]
    backend(server).complete(LLMRequest(messages=history, tools=[FLUENT_TOOL], tool_choice=FLUENT_TOOL.name))
    body = server.requests[0].body
    assert body["tool_choice"] == {"type": "function", "function": {"name": FLUENT_TOOL.name}}
    a, t = body["messages"][1], body["messages"][2]
    assert a["role"] == "assistant" and a["content"] is None
    assert a["tool_calls"][0]["id"] == "call_1" and a["tool_calls"][0]["type"] == "function"
    assert json.loads(a["tool_calls"][0]["function"]["arguments"]) == call.arguments  # JSON *string*
    assert t == {"role": "tool", "tool_call_id": "call_1", "content": "fluent added"}


def test_json_response_format(server):
    server.queue(openai_text('{"score": 0.9}'))
    backend(server).complete(req("rate it as JSON", response_format="json"))
    assert server.requests[0].body["response_format"] == {"type": "json_object"}


def test_401_is_terminal_auth_error_without_key(server, caplog):
    caplog.set_level(logging.DEBUG)
    server.queue(openai_error(401, f"Incorrect API key provided: {SECRET}.", code="invalid_api_key"))
    with pytest.raises(LLMAuthError) as ei:
        backend(server).complete(req())
    e = ei.value
    assert e.code == "llm_auth" and "TAPAS_LLM_API_KEY" in e.hint
    assert e.details["status"] == 401
    assert len(server.requests) == 1  # not retried
    assert_no_secret(e)
    assert SECRET not in caplog.text


def test_403_is_auth_error(server):
    server.queue(openai_error(403, "forbidden"))
    with pytest.raises(LLMAuthError):
        backend(server).complete(req())


def test_404_model_not_found(server):
    server.queue(openai_error(404, "The model `m1` does not exist", code="model_not_found"))
    with pytest.raises(LLMModelNotFound) as ei:
        backend(server).complete(req())
    assert ei.value.code == "llm_model_not_found" and "TAPAS_LLM_MODEL" in ei.value.hint
    assert len(server.requests) == 1


def test_ollama_style_400_model_not_found(server):
    server.queue(Reply(400, {"error": "model 'llama9' not found, try pulling it first"}))
    with pytest.raises(LLMModelNotFound):
        backend(server).complete(req())


def test_other_400_is_bad_request(server):
    server.queue(openai_error(400, "This model's maximum context length is 8192 tokens"))
    with pytest.raises(LLMBadRequest) as ei:
        backend(server).complete(req())
    assert "context length" in ei.value.message


def test_429_retry_after_honoured(server):
    server.queue(openai_error(429, "slow down", headers={"Retry-After": "0.4"}), openai_text("ok"))
    t0 = time.monotonic()
    resp = backend(server).complete(req())
    assert time.monotonic() - t0 >= 0.4
    assert resp.text == "ok" and resp.attempts == 2
    assert len(server.requests) == 2


def test_retry_after_ms_header(server):
    server.queue(openai_error(429, "slow down", headers={"retry-after-ms": "250"}), openai_text("ok"))
    t0 = time.monotonic()
    backend(server).complete(req())
    assert time.monotonic() - t0 >= 0.25


def test_500_twice_then_success(server):
    server.queue(openai_error(500, "boom"), Reply(502, "<html>bad gateway</html>"), openai_text("finally"))
    resp = backend(server).complete(req())
    assert resp.text == "finally" and resp.attempts == 3 and len(server.requests) == 3


@pytest.mark.anyio
async def test_500_twice_then_success_async(server):
    server.queue(openai_error(503, "busy"), openai_error(500, "boom"), openai_text("async ok"))
    resp = await backend(server).acomplete(req())
    assert resp.text == "async ok" and resp.attempts == 3


def test_retries_exhausted_is_unavailable(server):
    server.queue(*[openai_error(503, "overloaded")] * 4)
    with pytest.raises(LLMUnavailable) as ei:
        backend(server, retry=RetryPolicy(max_retries=2, base_delay_s=0.01, max_delay_s=0.02)).complete(req())
    e = ei.value
    assert e.code == "llm_unavailable" and e.retryable
    assert e.details["attempts"] == 3 and len(server.requests) == 3


def test_retry_after_beyond_budget_fails_fast(server):
    server.queue(openai_error(429, "quota", headers={"Retry-After": "3600"}))
    t0 = time.monotonic()
    with pytest.raises(LLMUnavailable) as ei:
        backend(server, retry=RetryPolicy(max_retries=3, max_total_wait_s=2)).complete(req())
    assert time.monotonic() - t0 < 1
    assert ei.value.details["retry_after_s"] == 3600


def test_malformed_json(server):
    server.queue(Reply(200, '{"choices": [ {"message": '))
    with pytest.raises(LLMBadResponse) as ei:
        backend(server).complete(req())
    assert ei.value.code == "llm_bad_response"


def test_missing_fields(server):
    server.queue(Reply(200, {"id": "x", "object": "chat.completion"}))
    with pytest.raises(LLMBadResponse, match="choices"):
        backend(server).complete(req())


def test_truncated_tool_call_arguments(server):
    server.queue(openai_tools([("call_t", FLUENT_TOOL.name, '{"fluent_name": "col')], finish="length"))
    with pytest.raises(LLMBadResponse) as ei:
        backend(server).complete(req(tools=[FLUENT_TOOL]))
    assert "max_tokens" in ei.value.message + (ei.value.hint or "")


def test_never_ending_response_is_bounded(server):
    server.queue(Reply(200, {}, delay_s=10), Reply(200, {}, delay_s=10))
    t0 = time.monotonic()
    with pytest.raises(LLMTimeout) as ei:
        backend(server, timeout_s=0.3, retry=RetryPolicy(max_retries=1, base_delay_s=0.01)).complete(req())
    assert time.monotonic() - t0 < 2.5
    assert ei.value.code == "llm_timeout" and ei.value.details["attempts"] == 2


@pytest.mark.anyio
async def test_trickling_response_hits_deadline_async(server):
    server.queue(Reply(200, {}, trickle_s=5))
    t0 = time.monotonic()
    with pytest.raises(LLMTimeout):
        await backend(server, timeout_s=0.4, retry=RetryPolicy(max_retries=0)).acomplete(req())
    assert time.monotonic() - t0 < 2


def test_connection_refused_is_bounded():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    b = OpenAIChatBackend(base_url=f"http://127.0.0.1:{port}/v1", model="m1", api_key=SECRET, retry=FAST)
    with pytest.raises(LLMUnavailable) as ei:
        b.complete(req())
    assert "connection error" in ei.value.message and ei.value.details["attempts"] == 4
    assert_no_secret(ei.value)


def test_auto_tool_mode_falls_back_to_json_in_text(server):
    server.queue(
        Reply(400, {"error": {"message": "registry.ollama.ai/library/gemma:2b does not support tools"}}),
        openai_text(
            'I need a colour fluent.\n```json\n{"tool": "missing_or_incorrect_fluent", '
            '"arguments": {"fluent_name": "color", "fluent_description": "block colour"}}\n```'
        ),
        openai_text("no tool needed"),
    )
    b = backend(server)
    resp = b.complete(req(tools=[FLUENT_TOOL]))
    assert len(server.requests) == 2
    assert "tools" in server.requests[0].body and "tools" not in server.requests[1].body
    system = server.requests[1].body["messages"][0]
    assert system["role"] == "system" and FLUENT_TOOL.name in system["content"] and "You are terse." in system["content"]
    assert resp.text == "I need a colour fluent."
    assert [c.name for c in resp.tool_calls] == [FLUENT_TOOL.name]
    assert resp.tool_calls[0].arguments == {"fluent_name": "color", "fluent_description": "block colour"}
    assert resp.finish_reason == "tool_calls"
    # the switch sticks: the next call goes straight to text mode
    assert b.complete(req(tools=[FLUENT_TOOL])).text == "no tool needed"
    assert len(server.requests) == 3 and "tools" not in server.requests[2].body


def test_text_tool_mode_renders_history(server):
    server.queue(openai_text("final answer"))
    call = ToolCall(id="c9", name=FLUENT_TOOL.name, arguments={"fluent_name": "size", "fluent_description": "d"})
    msgs = [Message.system("sys"), Message.user("u"), Message.assistant("thinking", [call]), Message.tool_result("c9", "added", name=FLUENT_TOOL.name)]
    resp = backend(server, tool_mode="text").complete(LLMRequest(messages=msgs, tools=[FLUENT_TOOL]))
    sent = server.requests[0].body["messages"]
    assert [m["role"] for m in sent] == ["system", "user", "assistant", "user"]
    assert '"tool": "missing_or_incorrect_fluent"' in sent[2]["content"]
    assert "c9" in sent[3]["content"] and "added" in sent[3]["content"]
    assert resp.text == "final answer" and resp.tool_calls == []


def test_secret_never_logged(server, caplog):
    caplog.set_level(logging.DEBUG)
    server.queue(openai_error(500, f"echo {SECRET}"), openai_text("ok"), openai_error(400, f"bad key {SECRET}"))
    b = backend(server)
    b.complete(req())
    with pytest.raises(LLMBadRequest) as ei:
        b.complete(req())
    assert_no_secret(ei.value)
    assert SECRET not in caplog.text and "retry" in caplog.text
    assert SECRET not in repr(b)


def test_bad_base_url_is_a_config_error_not_retried():
    from tapas_mcp.errors import ConfigError

    t0 = time.monotonic()
    with pytest.raises(ConfigError) as ei:
        OpenAIChatBackend(base_url="127.0.0.1:11434/v1", model="m", api_key=SECRET, retry=RetryPolicy(base_delay_s=1)).complete(req())
    assert time.monotonic() - t0 < 0.5
    assert ei.value.code == "llm_config_invalid" and "TAPAS_LLM_BASE_URL" in ei.value.hint
    assert_no_secret(ei.value)


def test_redact_helper():
    from tapas_mcp.llm.http import redact

    assert redact(f"key {SECRET} end", (SECRET,)) == "key *** end"
    assert redact("http://bob:hunter2@host/v1") == "http://***@host/v1"
    assert "abcdefghijklmnop" not in redact("Incorrect API key provided: sk-abcdefghijklmnopqrst")


def test_vllm_style_tool_refusal_triggers_text_mode(server):
    server.queue(
        openai_error(400, '"auto" tool choice requires --enable-auto-tool-choice and --tool-call-parser to be set'),
        openai_text('```json\n{"tool": "missing_or_incorrect_fluent", "arguments": {"fluent_name": "size", "fluent_description": "d"}}\n```'),
    )
    resp = backend(server).complete(req(tools=[FLUENT_TOOL]))
    assert resp.tool_calls[0].arguments["fluent_name"] == "size" and resp.text == ""


def test_native_mode_does_not_fall_back(server):
    server.queue(Reply(400, {"error": {"message": "model does not support tools"}}))
    with pytest.raises(LLMBadRequest):
        backend(server, tool_mode="native").complete(req(tools=[FLUENT_TOOL]))
    assert len(server.requests) == 1


@pytest.mark.anyio
async def test_async_cancellation_aborts_request(server):
    import asyncio

    server.queue(Reply(200, {}, delay_s=10))
    t0 = time.monotonic()
    with pytest.raises(asyncio.TimeoutError):
        await asyncio.wait_for(backend(server, timeout_s=30).acomplete(req()), 0.2)
    assert time.monotonic() - t0 < 1


def test_shared_sync_backend_across_threads(server):
    from concurrent.futures import ThreadPoolExecutor

    server.queue(*[openai_text(f"r{i}") for i in range(8)])
    b = backend(server)
    with ThreadPoolExecutor(4) as ex:
        texts = sorted(ex.map(lambda _: b.complete(req()).text, range(8)))
    b.close()
    assert texts == sorted(f"r{i}" for i in range(8)) and len(server.requests) == 8
