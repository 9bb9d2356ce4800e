"""Anthropic Messages and Azure OpenAI backends against local fake servers."""

from __future__ import annotations

import json
import time

import httpx
import pytest

from llm_fakes import SECRET, Reply, anthropic_error, anthropic_reply, openai_error, openai_text, openai_tools
from tapas_mcp.llm import (
    AnthropicBackend,
    AzureOpenAIBackend,
    LLMAuthError,
    LLMBadResponse,
    LLMModelNotFound,
    LLMRequest,
    LLMTimeout,
    Message,
    RetryPolicy,
    ToolCall,
    ToolSpec,
)

FAST = RetryPolicy(max_retries=3, base_delay_s=0.01, max_delay_s=0.05, max_total_wait_s=5)
OBJ_TOOL = ToolSpec(
    name="missing_objects",
    description="Ask the initial-state generator for missing objects.",
    parameters={"type": "object", "properties": {"object_type": {"type": "string"}, "object_description": {"type": "string"}}},
)


def anthropic(server, **kw) -> AnthropicBackend:
    kw.setdefault("retry", FAST)
    kw.setdefault("timeout_s", 5)
    return AnthropicBackend(base_url=server.url, model="claude-test", api_key=SECRET, **kw)


def azure(server, **kw) -> AzureOpenAIBackend:
    kw.setdefault("retry", FAST)
    return AzureOpenAIBackend(base_url=server.url, model="gpt4o-deploy", api_key=SECRET, api_version="2024-10-21", **kw)


# -- Anthropic --------------------------------------------------------------------------------


def test_anthropic_text_request_shape(server):
    server.queue(anthropic_reply([{"type": "text", "text": "Hello"}], input_tokens=21, output_tokens=4))
    resp = anthropic(server).complete(
        LLMRequest(messages=[Message.system("Be brief."), Message.system("Use UP."), Message.user("hi")], metadata={"agent": "critic"})
    )
    (r,) = server.requests
    assert r.path == "/v1/messages"
    assert r.headers["x-api-key"] == SECRET
    assert r.headers["anthropic-version"] == "2023-06-01"
    assert "authorization" not in r.headers
    assert r.body["model"] == "claude-test"
    assert r.body["max_tokens"] == 4096  # required: the default is always sent
    assert r.body["temperature"] == 0.0
    assert r.body["system"] == "Be brief.\n\nUse UP."
    assert r.body["messages"] == [{"role": "user", "content": [{"type": "text", "text": "hi"}]}]
    assert "tools" not in r.body
    assert resp.text == "Hello" and resp.finish_reason == "stop" and resp.provider == "anthropic"
    assert (resp.usage.input_tokens, resp.usage.output_tokens) == (21, 4)
    assert resp.raw_id == "msg_01" and resp.model == "claude-test"


@pytest.mark.anyio
async def test_anthropic_tool_use_and_tool_result_blocks(server):
    server.queue(
        anthropic_reply(
            [
                {"type": "text", "text": "Need objects."},
                {"type": "tool_use", "id": "toolu_1", "name": "missing_objects", "input": {"object_type": "block", "object_description": "a blue block"}},
            ],
            stop="tool_use",
        )
    )
    history = [
        Message.user("goal: blue on red"),
        Message.assistant("checking", [ToolCall(id="toolu_0", name="missing_objects", arguments={"object_type": "table"})]),
        Message.tool_result("toolu_0", "added table t1", name="missing_objects"),
        Message.tool_result("toolu_x", "failed", is_error=True),
        Message.user("continue"),
    ]
    resp = await anthropic(server).acomplete(LLMRequest(messages=history, tools=[OBJ_TOOL], tool_choice="required", max_tokens=300))
    body = server.requests[0].body
    assert body["max_tokens"] == 300
    assert body["tools"] == [{"name": "missing_objects", "description": OBJ_TOOL.description, "input_schema": OBJ_TOOL.parameters}]
    assert body["tool_choice"] == {"type": "any"}
    assert [m["role"] for m in body["messages"]] == ["user", "assistant", "user"]
    assert body["messages"][1]["content"] == [
        {"type": "text", "text": "checking"},
        {"type": "tool_use", "id": "toolu_0", "name": "missing_objects", "input": {"object_type": "table"}},
    ]
    assert body["messages"][2]["content"] == [
        {"type": "tool_result", "tool_use_id": "toolu_0", "content": "added table t1"},
        {"type": "tool_result", "tool_use_id": "toolu_x", "content": "failed", "is_error": True},
        {"type": "text", "text": "continue"},
    ]
    assert resp.text == "Need objects." and resp.finish_reason == "tool_calls"
    assert resp.tool_calls == [ToolCall(id="toolu_1", name="missing_objects", arguments={"object_type": "block", "object_description": "a blue block"})]


def test_anthropic_tool_choice_mapping(server):
    server.queue(anthropic_reply([{"type": "text", "text": "a"}]), anthropic_reply([{"type": "text", "text": "b"}]))
    b = anthropic(server)
    b.complete(LLMRequest(messages=[Message.user("x")], tools=[OBJ_TOOL], tool_choice="missing_objects"))
    b.complete(LLMRequest(messages=[Message.user("x")], tools=[OBJ_TOOL], tool_choice="none", response_format="json"))
    assert server.requests[0].body["tool_choice"] == {"type": "tool", "name": "missing_objects"}
    assert server.requests[1].body["tool_choice"] == {"type": "none"}
    assert "JSON" in server.requests[1].body["system"]


def test_anthropic_401_and_404(server):
    server.queue(anthropic_error(401, "authentication_error", "invalid x-api-key"), anthropic_error(404, "not_found_error", "model: claude-nope"))
    b = anthropic(server)
    with pytest.raises(LLMAuthError) as ei:
        b.complete(LLMRequest(messages=[Message.user("x")]))
    assert "TAPAS_LLM_API_KEY" in ei.value.hint and SECRET not in str(ei.value)
    with pytest.raises(LLMModelNotFound) as ei2:
        b.complete(LLMRequest(messages=[Message.user("x")]))
    assert ei2.value.details["provider_code"] == "not_found_error"


def test_anthropic_529_overloaded_then_success(server):
    server.queue(anthropic_error(529, "overloaded_error", "Overloaded"), anthropic_error(429, "rate_limit_error", "slow", {"retry-after": "0.2"}),
                 anthropic_reply([{"type": "text", "text": "ok"}]))
    t0 = time.monotonic()
    resp = anthropic(server).complete(LLMRequest(messages=[Message.user("x")]))
    assert resp.text == "ok" and resp.attempts == 3 and time.monotonic() - t0 >= 0.2


def test_anthropic_truncated_tool_use(server):
    server.queue(anthropic_reply([{"type": "tool_use", "id": "toolu_2", "name": "missing_objects", "input": {}}], stop="max_tokens"))
    with pytest.raises(LLMBadResponse, match="max_tokens"):
        anthropic(server).complete(LLMRequest(messages=[Message.user("x")], tools=[OBJ_TOOL]))


def test_anthropic_malformed_and_missing_content(server):
    server.queue(Reply(200, "not json at all"), Reply(200, {"id": "msg", "type": "message"}))
    b = anthropic(server)
    with pytest.raises(LLMBadResponse):
        b.complete(LLMRequest(messages=[Message.user("x")]))
    with pytest.raises(LLMBadResponse, match="content"):
        b.complete(LLMRequest(messages=[Message.user("x")]))


def test_anthropic_timeout_bounded(server):
    server.queue(Reply(200, {}, delay_s=10))
    t0 = time.monotonic()
    with pytest.raises(LLMTimeout):
        anthropic(server, timeout_s=0.3, retry=RetryPolicy(max_retries=0)).complete(LLMRequest(messages=[Message.user("x")]))
    assert time.monotonic() - t0 < 1.5


def test_anthropic_base_url_with_v1(server):
    server.queue(anthropic_reply([{"type": "text", "text": "ok"}]))
    AnthropicBackend(base_url=server.url + "/v1/", model="c", api_key="k", retry=FAST).complete(LLMRequest(messages=[Message.user("x")]))
    assert server.requests[0].path == "/v1/messages"


# -- Azure ------------------------------------------------------------------------------------


def test_azure_deployment_url_and_api_key_header(server):
    server.queue(openai_tools([("call_z", "missing_objects", '{"object_type": "robot"}')]))
    resp = azure(server).complete(LLMRequest(messages=[Message.user("x")], tools=[OBJ_TOOL], max_tokens=50))
    (r,) = server.requests
    assert r.path == "/openai/deployments/gpt4o-deploy/chat/completions"
    assert r.query == {"api-version": ["2024-10-21"]}
    assert r.headers["api-key"] == SECRET and "authorization" not in r.headers
    assert "model" not in r.body
    assert r.body["max_tokens"] == 50 and r.body["tools"][0]["function"]["name"] == "missing_objects"
    assert resp.provider == "azure" and resp.tool_calls[0].arguments == {"object_type": "robot"}


def test_azure_explicit_deployment_and_openai_suffix(server):
    server.queue(openai_text("ok"))
    AzureOpenAIBackend(base_url=server.url + "/openai", model="gpt-4o", deployment="prod-4o", api_key="k", retry=FAST).complete(
        LLMRequest(messages=[Message.user("x")])
    )
    assert server.requests[0].path == "/openai/deployments/prod-4o/chat/completions"


def test_azure_errors(server):
    server.queue(
        openai_error(401, "Access denied due to invalid subscription key."),
        openai_error(404, "The API deployment for this resource does not exist.", code="DeploymentNotFound"),
    )
    b = azure(server)
    with pytest.raises(LLMAuthError) as ei:
        b.complete(LLMRequest(messages=[Message.user("x")]))
    assert "api-key" in ei.value.hint
    with pytest.raises(LLMModelNotFound):
        b.complete(LLMRequest(messages=[Message.user("x")]))


# -- wire-level checks with an httpx MockTransport ------------------------------------------


def test_mock_transport_wire_check():
    seen = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(200, json={"content": [{"type": "text", "text": "mock"}], "stop_reason": "end_turn", "usage": {}})

    b = AnthropicBackend(model="c", api_key="k", transport=httpx.MockTransport(handler))
    resp = b.complete(LLMRequest(messages=[Message.user("x")]))
    assert str(seen[0].url) == "https://api.anthropic.com/v1/messages"
    assert json.loads(seen[0].content)["messages"][0]["role"] == "user"
    assert resp.text == "mock" and resp.usage.input_tokens == 0


def test_azure_v1_form(server):
    server.queue(openai_text("ok"))
    AzureOpenAIBackend(base_url=server.url + "/openai/v1/", model="my-dep", api_key="k", api_version="v1", retry=FAST).complete(
        LLMRequest(messages=[Message.user("x")])
    )
    r = server.requests[0]
    assert r.path == "/openai/v1/chat/completions" and r.query == {} and r.body["model"] == "my-dep" and r.headers["api-key"] == "k"
