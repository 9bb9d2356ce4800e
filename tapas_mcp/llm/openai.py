"""OpenAI-compatible chat completions (OpenAI, vLLM, Ollama, llama.cpp, LM Studio, LiteLLM,
OpenRouter, ...) and Azure OpenAI deployments, over httpx with streaming off.

Tool calling is native (``tools`` / ``tool_calls`` with JSON-string arguments) or, for models
without it, the JSON-in-text convention of :mod:`tapas_mcp.llm.texttools`. ``tool_mode``:

* ``"native"`` - always send ``tools``;
* ``"text"`` - always describe tools in the system prompt and parse fenced JSON replies;
* ``"auto"`` (default) - native, switching to text (for the life of the backend) when the server
  answers 400 "does not support tools".
"""

from __future__ import annotations

import json
import logging
from typing import Any, Callable, Literal

from tapas_mcp.llm.exceptions import LLMBadRequest
from tapas_mcp.llm.http import HTTPBackend, bad_response
from tapas_mcp.llm.texttools import new_call_id, parse_tool_reply, to_text_messages
from tapas_mcp.llm.types import FinishReason, LLMRequest, LLMResponse, Message, ToolCall, Usage

__all__ = ["OpenAIChatBackend", "AzureOpenAIBackend", "ToolMode", "DEFAULT_AZURE_API_VERSION"]

log = logging.getLogger("tapas_mcp.llm")

ToolMode = Literal["auto", "native", "text"]
DEFAULT_AZURE_API_VERSION = "2024-10-21"
JSON_INSTRUCTION = "Reply with a single JSON object and nothing else."

_FINISH: dict[str, FinishReason] = {
    "stop": "stop",
    "length": "length",
    "tool_calls": "tool_calls",
    "function_call": "tool_calls",
    "content_filter": "content_filter",
}


def _message_json(m: Message) -> dict[str, Any]:
    if m.role == "tool":
        return {"role": "tool", "tool_call_id": m.tool_call_id, "content": m.content}
    out: dict[str, Any] = {"role": m.role, "content": m.content}
    if m.tool_calls:
        out["content"] = m.content or None
        out["tool_calls"] = [
            {"id": c.id, "type": "function", "function": {"name": c.name, "arguments": json.dumps(c.arguments)}}
            for c in m.tool_calls
        ]
    return out


def _content_text(content: Any) -> str:
    if content is None:
        return ""
    if isinstance(content, str):
        return content
    if isinstance(content, list):  # some servers return content parts
        return "".join(p.get("text", "") for p in content if isinstance(p, dict))
    return str(content)


class OpenAIChatBackend(HTTPBackend):
    """``POST {base_url}/chat/completions`` with ``Authorization: Bearer <key>`` (key optional for
    local servers). ``max_tokens_param`` may be set to ``"max_completion_tokens"`` for models that
    reject ``max_tokens``."""

    provider = "openai"

    def __init__(
        self,
        *,
        model: str,
        base_url: str = "https://api.openai.com/v1",
        api_key: str | None = None,
        tool_mode: ToolMode = "auto",
        max_tokens_param: str = "max_tokens",
        **kwargs: Any,
    ) -> None:
        super().__init__(model=model, base_url=base_url, api_key=api_key, **kwargs)
        if tool_mode not in ("auto", "native", "text"):
            raise ValueError(f"tool_mode must be auto, native or text, not {tool_mode!r}")
        self.tool_mode: ToolMode = tool_mode
        self.max_tokens_param = max_tokens_param
        self._text_tools = tool_mode == "text"

    def _url(self) -> str:
        return f"{self.base_url}/chat/completions"

    def _auth_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self._api_key}"} if self._api_key else {}

    def _include_model(self) -> bool:
        return True

    def _prepare(self, request: LLMRequest) -> tuple[dict, Callable[[dict], LLMResponse]]:
        text_mode = bool(request.tools) and self._text_tools
        if text_mode:
            messages = [_message_json(m) for m in to_text_messages(request)]
        else:
            messages = [_message_json(m) for m in request.messages]
        if request.response_format == "json" and not any("json" in str(m.get("content") or "").lower() for m in messages):
            messages.insert(0, {"role": "system", "content": JSON_INSTRUCTION})
        body: dict[str, Any] = {"messages": messages, "temperature": self._temperature(request), "stream": False}
        if self._include_model():
            body = {"model": self.model, **body}
        max_tokens = request.max_tokens or self.default_max_tokens
        if max_tokens:
            body[self.max_tokens_param] = max_tokens
        if request.tools and not text_mode:
            body["tools"] = [
                {"type": "function", "function": {"name": t.name, "description": t.description, "parameters": t.parameters}}
                for t in request.tools
            ]
            if request.tool_choice in ("auto", "none", "required"):
                body["tool_choice"] = request.tool_choice
            elif request.tool_choice:
                body["tool_choice"] = {"type": "function", "function": {"name": request.tool_choice}}
        if request.response_format == "json":
            body["response_format"] = {"type": "json_object"}
        return body, lambda data: self._parse(data, request, text_mode)

    def _parse(self, data: dict, request: LLMRequest, text_mode: bool) -> LLMResponse:
        choices = data.get("choices")
        if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
            if "error" in data:
                msg = data["error"].get("message") if isinstance(data["error"], dict) else data["error"]
                raise bad_response(self, f"{self.provider} returned an error object: {msg}")
            raise bad_response(self, f"{self.provider} response has no 'choices'", hint="is TAPAS_LLM_BASE_URL an OpenAI-compatible API?")
        choice = choices[0]
        msg = choice.get("message")
        if not isinstance(msg, dict):
            raise bad_response(self, f"{self.provider} response choice has no 'message'")
        finish = _FINISH.get(str(choice.get("finish_reason") or "stop"), "other")
        text = _content_text(msg.get("content"))
        calls: list[ToolCall] = []
        raw_calls = msg.get("tool_calls") or []
        if msg.get("function_call"):  # legacy single function call
            raw_calls = [*raw_calls, {"id": None, "function": msg["function_call"]}]
        if not isinstance(raw_calls, list):
            raise bad_response(self, "'tool_calls' is not a list")
        for tc in raw_calls:
            fn = tc.get("function") if isinstance(tc, dict) else None
            name = fn.get("name") if isinstance(fn, dict) else None
            if not name:
                raise bad_response(self, "a tool call has no function name")
            calls.append(ToolCall(id=tc.get("id") or new_call_id(), name=name, arguments=self._arguments(name, fn.get("arguments"), finish)))
        if text_mode:
            text, parsed = parse_tool_reply(text, request.tools, truncated=finish == "length")
            calls.extend(parsed)
        if calls and finish == "stop":
            finish = "tool_calls"
        usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
        return LLMResponse(
            text=text,
            tool_calls=calls,
            finish_reason=finish,
            usage=Usage(input_tokens=int(usage.get("prompt_tokens") or 0), output_tokens=int(usage.get("completion_tokens") or 0)),
            model=str(data.get("model") or self.model),
            provider=self.provider,
            raw_id=data.get("id"),
        )

    def _arguments(self, name: str, raw: Any, finish: FinishReason) -> dict:
        if raw is None or raw == "":
            return {}
        if isinstance(raw, dict):
            return raw
        try:
            value = json.loads(raw) if isinstance(raw, str) else None
        except ValueError:
            value = None
            truncated = finish == "length"
            raise bad_response(
                self,
                f"the arguments of tool call {name!r} are not valid JSON"
                + (" (the reply was cut off at max_tokens)" if truncated else ""),
                hint="raise max_tokens" if truncated else "ask the model again",
                finish_reason=finish,
            ) from None
        if not isinstance(value, dict):
            raise bad_response(self, f"the arguments of tool call {name!r} are not a JSON object")
        return value

    def complete(self, request: LLMRequest) -> LLMResponse:
        try:
            return super().complete(request)
        except LLMBadRequest as exc:
            if not self._switch_to_text(request, exc):
                raise
            return super().complete(request)

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        try:
            return await super().acomplete(request)
        except LLMBadRequest as exc:
            if not self._switch_to_text(request, exc):
                raise
            return await super().acomplete(request)

    def _switch_to_text(self, request: LLMRequest, exc: LLMBadRequest) -> bool:
        if self.tool_mode == "auto" and request.tools and not self._text_tools and exc.details.get("tools_unsupported"):
            log.warning("%s model %s has no native tool calling; using JSON-in-text tool calls", self.provider, self.model)
            self._text_tools = True
            return True
        return False


class AzureOpenAIBackend(OpenAIChatBackend):
    """Azure OpenAI: ``POST {base_url}/openai/deployments/{deployment}/chat/completions?api-version=…``
    with an ``api-key`` header (``model`` is not sent: the deployment decides). ``deployment``
    defaults to ``model``; ``api_version="v1"`` uses the v1 form (see :attr:`v1`)."""

    provider = "azure"

    def __init__(
        self,
        *,
        model: str,
        base_url: str,
        api_key: str | None = None,
        api_version: str = DEFAULT_AZURE_API_VERSION,
        deployment: str | None = None,
        **kwargs: Any,
    ) -> None:
        base = base_url.rstrip("/")
        for suffix in ("/openai/v1", "/openai"):
            if base.endswith(suffix):
                base = base[: -len(suffix)]
                break
        super().__init__(model=model, base_url=base, api_key=api_key, **kwargs)
        self.api_version = api_version or DEFAULT_AZURE_API_VERSION
        self.deployment = deployment or model

    @property
    def v1(self) -> bool:
        """``api_version="v1"`` selects Azure's v1 API: ``{base}/openai/v1/chat/completions`` with
        the deployment as ``model`` in the body."""
        return self.api_version == "v1"

    def _url(self) -> str:
        if self.v1:
            return f"{self.base_url}/openai/v1/chat/completions"
        return f"{self.base_url}/openai/deployments/{self.deployment}/chat/completions?api-version={self.api_version}"

    def _auth_headers(self) -> dict[str, str]:
        return {"api-key": self._api_key} if self._api_key else {}

    def _include_model(self) -> bool:
        return self.v1

    def _prepare(self, request: LLMRequest) -> tuple[dict, Callable[[dict], LLMResponse]]:
        body, parse = super()._prepare(request)
        if self.v1:
            body["model"] = self.deployment
        return body, parse

    def _auth_hint(self) -> str:
        return "set TAPAS_LLM_API_KEY to the Azure OpenAI resource key (sent as the api-key header)"
