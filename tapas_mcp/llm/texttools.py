"""JSON-in-text tool calling, for models (or channels such as MCP sampling) without native tools.

The tools are described in the system prompt; the model calls one by replying with a fenced
JSON block::

    ```json
    {"tool": "missing_objects", "arguments": {"object_type": "block", "object_description": "..."}}
    ```

A JSON list of such objects (or several blocks) calls several tools. Earlier tool calls and
their results are rendered back into plain text so the whole conversation is text only.
"""

from __future__ import annotations

import json
import re
import uuid
from typing import Any

from tapas_mcp.llm.exceptions import LLMBadResponse
from tapas_mcp.llm.types import LLMRequest, Message, ToolCall, ToolSpec

__all__ = ["render_tool_prompt", "to_text_messages", "parse_tool_reply", "new_call_id"]

_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+\-]*)[ \t]*\r?\n?(.*?)```", re.DOTALL)
_JSON_LANGS = ("", "json", "jsonc", "json5", "tool", "tool_call")
_OPEN_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+\-]*)")


def new_call_id() -> str:
    """A fresh tool-call id for calls parsed out of text."""
    return "call_" + uuid.uuid4().hex[:16]


def render_tool_prompt(tools: list[ToolSpec], tool_choice: str | None = None) -> str:
    """The system-prompt section that describes the tools and the calling convention."""
    if not tools or tool_choice == "none":
        return "Do not call any tool in this reply."
    lines = [
        "## Tools",
        "You can call the tools below. To call a tool, reply with a fenced JSON block and nothing else:",
        "```json",
        '{"tool": "<tool name>", "arguments": {<arguments matching the tool\'s parameters>}}',
        "```",
        "To call several tools at once, put a JSON list of such objects in the block.",
        "After a call you receive its result in the next message. To answer without a tool, reply "
        "normally and do not write a JSON block with a \"tool\" key.",
        "",
        "Available tools:",
    ]
    for t in tools:
        lines.append(f"- {t.name}: {t.description.strip() or '(no description)'}")
        lines.append(f"  parameters (JSON schema): {json.dumps(t.parameters, sort_keys=True)}")
    if tool_choice == "required":
        lines.append("\nYou MUST call at least one tool in this reply.")
    elif tool_choice and tool_choice != "auto":
        lines.append(f"\nYou MUST call the tool `{tool_choice}` in this reply.")
    return "\n".join(lines)


def _call_block(calls: list[ToolCall]) -> str:
    items = [{"tool": c.name, "arguments": c.arguments} for c in calls]
    payload = items[0] if len(items) == 1 else items
    return "```json\n" + json.dumps(payload, ensure_ascii=False) + "\n```"


def to_text_messages(request: LLMRequest, *, extra_system: str | None = None) -> list[Message]:
    """The conversation as system/user/assistant text messages (tools described in the system
    prompt, tool calls as JSON blocks, tool results as user messages). Exactly one system message
    comes first when there is any system text."""
    system_parts = [request.system_text()]
    if request.tools:
        system_parts.append(render_tool_prompt(request.tools, request.tool_choice))
    if extra_system:
        system_parts.append(extra_system)
    system = "\n\n".join(p for p in system_parts if p)
    out: list[Message] = [Message.system(system)] if system else []
    for m in request.messages:
        if m.role == "system":
            continue
        if m.role == "assistant":
            text = m.content
            if m.tool_calls:
                text = (text + "\n\n" if text else "") + _call_block(m.tool_calls)
            out.append(Message.assistant(text))
        elif m.role == "tool":
            label = f"`{m.name}`" if m.name else "the tool"
            status = "failed" if m.is_error else "returned"
            out.append(Message.user(f"Tool result (call {m.tool_call_id}): {label} {status}:\n{m.content}"))
        else:
            out.append(Message.user(m.content))
    return out


def _as_calls(obj: Any, tools: dict[str, ToolSpec]) -> list[ToolCall] | None:
    """Tool calls in a decoded JSON value, or None when it is not a tool-call payload."""
    items = obj if isinstance(obj, list) else [obj]
    if not items or not all(isinstance(i, dict) and ("tool" in i or ("name" in i and "arguments" in i)) for i in items):
        return None
    calls = []
    for item in items:
        name = item.get("tool", item.get("name"))
        args = item.get("arguments", item.get("args", {}))
        if isinstance(args, str):
            try:
                args = json.loads(args) if args.strip() else {}
            except ValueError:
                raise LLMBadResponse(
                    f"the arguments of tool call {name!r} are not valid JSON", hint="write arguments as a JSON object"
                ) from None
        if args is None:
            args = {}
        if not isinstance(name, str) or name not in tools:
            raise LLMBadResponse(
                f"the reply calls an unknown tool {name!r}",
                hint=f"available tools: {', '.join(sorted(tools)) or '(none)'}",
            )
        if not isinstance(args, dict):
            raise LLMBadResponse(f"the arguments of tool call {name!r} must be a JSON object, got {type(args).__name__}")
        calls.append(ToolCall(id=new_call_id(), name=name, arguments=args))
    return calls


def parse_tool_reply(text: str, tools: list[ToolSpec], *, truncated: bool = False) -> tuple[str, list[ToolCall]]:
    """Split a text reply into (remaining text, tool calls).

    Raises :class:`LLMBadResponse` for a tool-call block that is malformed or cut off (``truncated``
    says the provider stopped at max_tokens, which makes the hint more precise), calls an unknown
    tool, or has non-object arguments. Blocks that are plain JSON data (no ``"tool"`` key) stay text.
    """
    by_name = {t.name: t for t in tools}
    if not text:
        return "", []
    hint = "the reply was cut off at max_tokens; raise max_tokens" if truncated else 'reply with one complete ```json {"tool": ..., "arguments": {...}}``` block'
    calls: list[ToolCall] = []
    kept: list[str] = []
    pos = 0
    for m in _FENCE.finditer(text):
        if m.group(1).lower() not in _JSON_LANGS:
            continue  # e.g. a ```python block: never a tool call
        body = m.group(2).strip()
        try:
            obj = json.loads(body)
        except ValueError:
            if '"tool"' in body:
                raise LLMBadResponse("a tool-call JSON block in the reply is malformed or truncated", hint=hint) from None
            continue
        found = _as_calls(obj, by_name)
        if found is None:
            continue
        kept.append(text[pos : m.start()])
        pos = m.end()
        calls.extend(found)
    rest = text[pos:]
    # an opening fence that never closed: a truncated tool call
    if text.count("```") % 2 == 1:
        tail = text[text.rfind("```") :]
        lang = _OPEN_FENCE.match(tail)
        if lang and lang.group(1).lower() in _JSON_LANGS and '"tool"' in tail:
            raise LLMBadResponse("the reply ends inside an unterminated tool-call JSON block", hint=hint)
    kept.append(rest)
    remaining = "".join(kept).strip()
    if not calls and tools:
        stripped = remaining.strip()
        if stripped.startswith(("{", "[")) and '"tool"' in stripped:
            try:
                obj = json.loads(stripped)
            except ValueError:
                raise LLMBadResponse("the reply looks like a tool call but is not valid JSON", hint=hint) from None
            found = _as_calls(obj, by_name)
            if found:
                return "", found
    return remaining, calls
