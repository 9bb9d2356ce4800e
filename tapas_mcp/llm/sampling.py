"""MCP client sampling as a backend: the client's own model answers.

This module does not import ``mcp``. The server layer provides a :class:`SamplingBridge`: an
async callable that sends a :class:`SamplingRequest` through ``sampling/createMessage`` and
returns a :class:`SamplingResult` (or just the reply text). Sampling is text only, so tools use the
JSON-in-text convention (:mod:`tapas_mcp.llm.texttools`). No retries: the client may be asking its
user to approve each request. Sampling is optional and never the only path.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, Field

from tapas_mcp.llm.exceptions import LLMError, LLMTimeout, LLMUnavailable
from tapas_mcp.llm.scripted import estimate_tokens
from tapas_mcp.llm.texttools import parse_tool_reply, to_text_messages
from tapas_mcp.llm.types import FinishReason, LLMRequest, LLMResponse, Usage

__all__ = ["SamplingMessage", "SamplingRequest", "SamplingResult", "SamplingBridge", "SamplingBackend"]

JSON_INSTRUCTION = "Reply with a single JSON object and nothing else."


class SamplingMessage(BaseModel):
    role: Literal["user", "assistant"]
    text: str


class SamplingRequest(BaseModel):
    """What the bridge sends as ``sampling/createMessage`` (text content only)."""

    messages: list[SamplingMessage]
    system_prompt: str | None = None
    max_tokens: int
    temperature: float = 0.0
    model_hint: str | None = Field(default=None, description="preferred model name (MCP modelPreferences.hints)")
    metadata: dict[str, Any] = Field(default_factory=dict)


class SamplingResult(BaseModel):
    text: str
    model: str | None = None
    stop_reason: str | None = Field(default=None, description="MCP stopReason: endTurn, maxTokens, stopSequence, ...")
    input_tokens: int | None = None
    output_tokens: int | None = None


@runtime_checkable
class SamplingBridge(Protocol):
    """Provided by the server layer; raises on refusal / unsupported client."""

    async def __call__(self, request: SamplingRequest) -> SamplingResult | str: ...


_STOP: dict[str, FinishReason] = {"endTurn": "stop", "stopSequence": "stop", "maxTokens": "length", "toolUse": "tool_calls"}


class SamplingBackend:
    """Adapter from :class:`LLMBackend` to a :class:`SamplingBridge`.

    ``loop``: the event loop the bridge lives on (the MCP session's). Sync :meth:`complete` called
    from another thread runs the bridge there; called with no loop at all it uses ``asyncio.run``.
    """

    provider = "sampling"

    def __init__(
        self,
        bridge: SamplingBridge,
        *,
        model_hint: str | None = None,
        default_max_tokens: int = 4096,
        timeout_s: float = 120.0,
        temperature: float = 0.0,
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        self._bridge = bridge
        self.model = model_hint or "client-sampling"
        self.model_hint = model_hint
        self.default_max_tokens = default_max_tokens
        self.timeout_s = timeout_s
        self.temperature = temperature
        self.loop = loop

    def __repr__(self) -> str:
        return f"SamplingBackend(model_hint={self.model_hint!r})"

    def to_sampling_request(self, request: LLMRequest) -> SamplingRequest:
        msgs = to_text_messages(request, extra_system=JSON_INSTRUCTION if request.response_format == "json" else None)
        system = msgs[0].content if msgs and msgs[0].role == "system" else None
        body = [SamplingMessage(role="assistant" if m.role == "assistant" else "user", text=m.content) for m in msgs if m.role != "system"]
        return SamplingRequest(
            messages=body,
            system_prompt=system,
            max_tokens=request.max_tokens or self.default_max_tokens,
            temperature=self.temperature if request.temperature is None else request.temperature,
            model_hint=self.model_hint,
            metadata=dict(request.metadata),
        )

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        sreq = self.to_sampling_request(request)
        t0 = time.monotonic()
        try:
            result = await asyncio.wait_for(self._bridge(sreq), self.timeout_s)
        except asyncio.TimeoutError:
            raise LLMTimeout(
                f"the MCP client did not answer the sampling request within {self.timeout_s:g}s",
                hint="raise TAPAS_LLM_TIMEOUT_S, or configure an HTTP backend (TAPAS_LLM_PROVIDER=openai|azure|anthropic)",
                details={"provider": self.provider},
            ) from None
        except LLMError:
            raise
        except Exception as exc:
            raise LLMUnavailable(
                f"MCP client sampling failed: {type(exc).__name__}: {exc}",
                hint="the client may not support sampling; configure an HTTP backend or use client-authored mode (pass `code`)",
                details={"provider": self.provider},
            ) from None
        if isinstance(result, str):
            result = SamplingResult(text=result)
        elif isinstance(result, dict):
            result = SamplingResult.model_validate(result)
        finish = _STOP.get(result.stop_reason or "endTurn", "other")
        text, calls = (result.text, [])
        if request.tools:
            text, calls = parse_tool_reply(result.text, request.tools, truncated=finish == "length")
        if calls and finish == "stop":
            finish = "tool_calls"
        estimated = result.input_tokens is None or result.output_tokens is None
        usage = Usage(
            input_tokens=result.input_tokens if result.input_tokens is not None else estimate_tokens(
                (sreq.system_prompt or "") + "".join(m.text for m in sreq.messages)
            ),
            output_tokens=result.output_tokens if result.output_tokens is not None else estimate_tokens(result.text),
            estimated=estimated,
        )
        return LLMResponse(
            text=text,
            tool_calls=calls,
            finish_reason=finish,
            usage=usage,
            latency_s=round(time.monotonic() - t0, 6),
            model=result.model or self.model,
            provider=self.provider,
        )

    def complete(self, request: LLMRequest) -> LLMResponse:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if self.loop is not None and self.loop.is_running() and running is not self.loop:
            fut = asyncio.run_coroutine_threadsafe(self.acomplete(request), self.loop)
            try:
                return fut.result(self.timeout_s + 5)
            except concurrent.futures.TimeoutError:
                fut.cancel()
                raise LLMTimeout("the MCP client did not answer the sampling request in time", details={"provider": self.provider}) from None
        if running is not None:
            raise LLMUnavailable(
                "SamplingBackend.complete() was called inside the event loop; use `await acomplete()` there",
                details={"provider": self.provider},
            )
        return asyncio.run(self.acomplete(request))
