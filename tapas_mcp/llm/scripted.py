"""A deterministic backend for tests (never the default).

``ScriptedBackend(["reply 1", tool_reply("missing_objects", object_type="block"), ...])`` answers
each call with the next reply; ``ScriptedBackend(fn)`` calls ``fn(request)`` for every call (like
pydantic-ai's ``FunctionModel``). A reply may be:

* a ``str`` - the text;
* a :class:`ToolCall` or a list of them - tool calls (ids generated when empty);
* a ``dict`` ``{"text": ..., "tool_calls": [{"name": ..., "arguments": {...}}], "finish_reason": ...}``;
* an :class:`LLMResponse` - returned as is (provider/model filled in);
* an ``Exception`` instance - raised (to simulate backend failures mid-conversation).

Every request is recorded in :attr:`ScriptedBackend.requests`. When the list runs out the call
raises :class:`LLMScriptExhausted` naming how many replies were consumed and what was asked.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Union

from tapas_mcp.llm.exceptions import LLMBadResponse, LLMScriptExhausted
from tapas_mcp.llm.texttools import new_call_id
from tapas_mcp.llm.types import LLMRequest, LLMResponse, ToolCall, Usage

__all__ = ["ScriptedBackend", "Reply", "tool_call", "tool_reply", "load_script", "estimate_tokens"]

Reply = Union[str, ToolCall, list, dict, LLMResponse, BaseException]


def estimate_tokens(text: str) -> int:
    """A rough, deterministic token estimate (4 characters per token)."""
    return (len(text) + 3) // 4 if text else 0


def tool_call(name: str, /, _id: str | None = None, **arguments: Any) -> ToolCall:
    """``tool_call("missing_objects", object_type="block")`` -> a :class:`ToolCall`."""
    return ToolCall(id=_id or new_call_id(), name=name, arguments=arguments)


def tool_reply(name: str, /, text: str = "", **arguments: Any) -> dict:
    """A scripted reply that calls one tool (optionally with some text)."""
    return {"text": text, "tool_calls": [{"name": name, "arguments": arguments}]}


def load_script(path: str | Path) -> list[Reply]:
    """Replies from a JSON file: a list of strings and/or ``{"text", "tool_calls"}`` objects."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, list) or not all(isinstance(i, (str, dict)) for i in data):
        raise ValueError(f"{path}: a script is a JSON list of strings or {{'text', 'tool_calls'}} objects")
    return list(data)


def _request_size(request: LLMRequest) -> int:
    parts = [m.content for m in request.messages] + [json.dumps(c.arguments) for m in request.messages for c in m.tool_calls]
    parts += [t.name + t.description + json.dumps(t.parameters) for t in request.tools]
    return estimate_tokens("".join(parts))


class ScriptedBackend:
    """Replays a script of replies, or answers with a function of the request."""

    provider = "scripted"

    def __init__(self, script: Iterable[Reply] | Callable[[LLMRequest], Reply], *, model: str = "scripted") -> None:
        self.model = model
        self._fn: Callable[[LLMRequest], Reply] | None = script if callable(script) else None
        self._replies: list[Reply] = [] if callable(script) else list(script)
        self._next = 0
        self._lock = threading.Lock()
        self.requests: list[LLMRequest] = []

    def __repr__(self) -> str:
        return f"ScriptedBackend(model={self.model!r}, remaining={self.remaining})"

    @property
    def remaining(self) -> int | None:
        """Replies left (``None`` for a function script)."""
        return None if self._fn else len(self._replies) - self._next

    @property
    def calls(self) -> int:
        return len(self.requests)

    def add(self, *replies: Reply) -> None:
        """Append replies to the script."""
        with self._lock:
            self._replies.extend(replies)

    def _reply_for(self, request: LLMRequest) -> Reply:
        with self._lock:
            self.requests.append(request)
            if self._fn is not None:
                fn = self._fn
            else:
                if self._next >= len(self._replies):
                    last_user = next((m.content for m in reversed(request.messages) if m.role in ("user", "tool")), "")
                    raise LLMScriptExhausted(
                        f"the scripted LLM ran out of replies after {len(self._replies)} "
                        f"(call {len(self.requests)} from agent {request.agent or '?'}; last message: {last_user[:200]!r})",
                        hint="add replies to the ScriptedBackend script (the test expected fewer LLM calls)",
                        details={"consumed": len(self._replies), "agent": request.agent},
                    )
                reply = self._replies[self._next]
                self._next += 1
                return reply
        return fn(request)

    def _to_response(self, reply: Reply, request: LLMRequest, t0: float) -> LLMResponse:
        if isinstance(reply, BaseException):
            raise reply
        if isinstance(reply, LLMResponse):
            resp = reply.model_copy(deep=True)
        elif isinstance(reply, str):
            resp = LLMResponse(text=reply)
        elif isinstance(reply, ToolCall):
            resp = LLMResponse(tool_calls=[reply])
        elif isinstance(reply, list):
            resp = LLMResponse(tool_calls=[self._call(c) for c in reply])
        elif isinstance(reply, dict):
            resp = LLMResponse(
                text=str(reply.get("text") or ""),
                tool_calls=[self._call(c) for c in reply.get("tool_calls") or []],
                finish_reason=reply.get("finish_reason") or "stop",
            )
        else:
            raise LLMBadResponse(f"scripted reply of unsupported type {type(reply).__name__}")
        if resp.tool_calls and resp.finish_reason == "stop":
            resp.finish_reason = "tool_calls"
        if resp.usage.total_tokens == 0:
            out = resp.text + "".join(json.dumps(c.arguments) for c in resp.tool_calls)
            resp.usage = Usage(input_tokens=_request_size(request), output_tokens=estimate_tokens(out), estimated=True)
        resp.provider = resp.provider or self.provider
        resp.model = resp.model or self.model
        resp.latency_s = resp.latency_s or round(time.monotonic() - t0, 6)
        return resp

    @staticmethod
    def _call(c: Any) -> ToolCall:
        if isinstance(c, ToolCall):
            return c
        if isinstance(c, dict):
            return ToolCall(id=c.get("id") or new_call_id(), name=c["name"], arguments=c.get("arguments") or {})
        raise LLMBadResponse(f"scripted tool call of unsupported type {type(c).__name__}")

    def complete(self, request: LLMRequest) -> LLMResponse:
        t0 = time.monotonic()
        reply = self._reply_for(request)
        if hasattr(reply, "__await__"):
            close = getattr(reply, "close", None)
            if close:
                close()
            raise LLMBadResponse("the scripted function is async: call `await acomplete()`, not complete()")
        return self._to_response(reply, request, t0)

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        t0 = time.monotonic()
        reply = self._reply_for(request)
        if hasattr(reply, "__await__"):
            reply = await reply  # an async function script
        return self._to_response(reply, request, t0)
