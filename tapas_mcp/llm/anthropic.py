"""Anthropic Messages API over httpx: ``POST {base_url}/v1/messages``.

Headers ``x-api-key`` and ``anthropic-version: 2023-06-01``; the system prompt is the top-level
``system`` field; tool calls are ``tool_use`` content blocks and their results ``tool_result``
blocks in the next user turn; ``max_tokens`` is always sent (it is required).
"""

from __future__ import annotations

from typing import Any, Callable

from tapas_mcp.llm.http import HTTPBackend, bad_response
from tapas_mcp.llm.types import FinishReason, LLMRequest, LLMResponse, ToolCall, Usage

__all__ = ["AnthropicBackend", "ANTHROPIC_VERSION", "DEFAULT_ANTHROPIC_MAX_TOKENS"]

ANTHROPIC_VERSION = "2023-06-01"
DEFAULT_ANTHROPIC_MAX_TOKENS = 4096
JSON_INSTRUCTION = "Reply with a single JSON object and nothing else."

_STOP: dict[str, FinishReason] = {
    "end_turn": "stop",
    "stop_sequence": "stop",
    "pause_turn": "stop",
    "max_tokens": "length",
    "tool_use": "tool_calls",
    "refusal": "content_filter",
}


def _messages(request: LLMRequest) -> list[dict[str, Any]]:
    """Non-system messages as Anthropic turns; consecutive same-role turns are merged (tool
    results therefore share one user turn)."""
    out: list[dict[str, Any]] = []
    for m in request.messages:
        if m.role == "system":
            continue
        blocks: list[dict[str, Any]] = []
        if m.role == "tool":
            role = "user"
            block: dict[str, Any] = {"type": "tool_result", "tool_use_id": m.tool_call_id, "content": m.content}
            if m.is_error:
                block["is_error"] = True
            blocks.append(block)
        else:
            role = m.role
            if m.content:
                blocks.append({"type": "text", "text": m.content})
            for c in m.tool_calls:
                blocks.append({"type": "tool_use", "id": c.id, "name": c.name, "input": c.arguments})
        if not blocks:
            continue
        if out and out[-1]["role"] == role:
            out[-1]["content"].extend(blocks)
        else:
            out.append({"role": role, "content": blocks})
    return out


class AnthropicBackend(HTTPBackend):
    """Anthropic Messages backend (base URL default ``https://api.anthropic.com``; a base URL
    ending in ``/v1`` is accepted too)."""

    provider = "anthropic"

    def __init__(
        self,
        *,
        model: str,
        api_key: str | None = None,
        base_url: str = "https://api.anthropic.com",
        anthropic_version: str = ANTHROPIC_VERSION,
        default_max_tokens: int | None = DEFAULT_ANTHROPIC_MAX_TOKENS,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            model=model, base_url=base_url, api_key=api_key, default_max_tokens=default_max_tokens or DEFAULT_ANTHROPIC_MAX_TOKENS, **kwargs
        )
        self.anthropic_version = anthropic_version

    def _url(self) -> str:
        return f"{self.base_url}/messages" if self.base_url.endswith("/v1") else f"{self.base_url}/v1/messages"

    def _auth_headers(self) -> dict[str, str]:
        h = {"anthropic-version": self.anthropic_version}
        if self._api_key:
            h["x-api-key"] = self._api_key
        return h

    def _auth_hint(self) -> str:
        return "set TAPAS_LLM_API_KEY to an Anthropic API key (sent as the x-api-key header)"

    def _prepare(self, request: LLMRequest) -> tuple[dict, Callable[[dict], LLMResponse]]:
        system = request.system_text()
        if request.response_format == "json":
            system = (system + "\n\n" if system else "") + JSON_INSTRUCTION
        body: dict[str, Any] = {
            "model": self.model,
            "max_tokens": request.max_tokens or self.default_max_tokens,
            "messages": _messages(request),
            "temperature": min(1.0, self._temperature(request)),  # Anthropic accepts 0..1
        }
        if system:
            body["system"] = system
        if request.tools:
            body["tools"] = [{"name": t.name, "description": t.description, "input_schema": t.parameters} for t in request.tools]
            choice = request.tool_choice
            if choice == "none":
                body["tool_choice"] = {"type": "none"}
            elif choice == "required":
                body["tool_choice"] = {"type": "any"}
            elif choice and choice != "auto":
                body["tool_choice"] = {"type": "tool", "name": choice}
        return body, self._parse

    def _parse(self, data: dict) -> LLMResponse:
        if data.get("type") == "error":
            err = data.get("error") if isinstance(data.get("error"), dict) else {}
            raise bad_response(self, f"anthropic returned an error object: {err.get('message', data)}")
        content = data.get("content")
        if not isinstance(content, list):
            raise bad_response(self, "anthropic response has no 'content' list", hint="is TAPAS_LLM_BASE_URL the Anthropic API?")
        finish = _STOP.get(str(data.get("stop_reason") or "end_turn"), "other")
        texts: list[str] = []
        calls: list[ToolCall] = []
        for block in content:
            if not isinstance(block, dict):
                raise bad_response(self, "a content block is not an object")
            kind = block.get("type")
            if kind == "text":
                texts.append(str(block.get("text", "")))
            elif kind == "tool_use":
                if finish == "length":
                    raise bad_response(
                        self,
                        f"the tool call {block.get('name')!r} was cut off at max_tokens",
                        hint="raise max_tokens",
                        finish_reason=finish,
                    )
                name, args, cid = block.get("name"), block.get("input", {}), block.get("id")
                if not name or not cid:
                    raise bad_response(self, "a tool_use block lacks its name or id")
                if not isinstance(args, dict):
                    raise bad_response(self, f"the input of tool call {name!r} is not a JSON object")
                calls.append(ToolCall(id=str(cid), name=str(name), arguments=args))
        usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
        input_tokens = sum(int(usage.get(k) or 0) for k in ("input_tokens", "cache_creation_input_tokens", "cache_read_input_tokens"))
        return LLMResponse(
            text="".join(texts),
            tool_calls=calls,
            finish_reason=finish,
            usage=Usage(input_tokens=input_tokens, output_tokens=int(usage.get("output_tokens") or 0)),
            model=str(data.get("model") or self.model),
            provider=self.provider,
            raw_id=data.get("id"),
        )
