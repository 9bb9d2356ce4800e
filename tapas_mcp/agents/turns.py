"""The one turn loop every agent runs on, and the one tool abstraction.

* :class:`AgentLLM` - an agent's access to its LLM: every request is built here (the agent's name
  and workspace in the metadata for usage metering, the token limit, JSON replies, tool choice);
* :class:`Tool` - a pydantic argument model plus an async handler; its LLM schema
  (:attr:`Tool.spec`) is derived once from the model (:func:`tool_spec`), and the MCP tools that
  mirror an agent tool take their parameters from the same model;
* :class:`Toolbox` - the tools an agent is offered in one conversation: dispatch by the call's
  name, argument validation, unknown tools and bad arguments answered as tool errors (the model
  sees them and can correct itself), never raised;
* :class:`Transcript` - the state of a conversation (messages without the system prompt, the tool
  calls of the last turn not answered yet, the number of turns with tool calls); it is a pydantic
  model so a suspended conversation can be stored and continued in a later call;
* :func:`converse` - the loop: answer pending tool calls (in order; a handler may end the loop,
  or raise to suspend it with the rest still pending), ask the LLM, hand a reply without tool
  calls to ``on_reply``, which either ends the loop with a value or adds feedback and continues.
  It is a coroutine: cancelling the task cancels the LLM call or tool handler in progress.

Single-shot agents (critic, intent checker, validator) are a conversation without tools whose
``on_reply`` always ends it (:func:`ask`).
"""

from __future__ import annotations

import functools
from collections.abc import Awaitable, Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, Field, ValidationError

from tapas_mcp.llm import LLMBackend, LLMRequest, LLMResponse, Message, ToolCall, ToolSpec

__all__ = ["AgentLLM", "Tool", "ToolResult", "Toolbox", "Transcript", "CONTINUE", "converse", "ask", "tool_spec"]


class _Continue:
    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return "CONTINUE"


#: returned by ``on_reply`` / ``after_tools`` to keep the conversation going
CONTINUE: Any = _Continue()


@dataclass(frozen=True)
class AgentLLM:
    """One agent's LLM: ``await llm(messages, tools=..., json_reply=...)`` -> :class:`LLMResponse`."""

    backend: LLMBackend
    agent: str
    workspace: str | None = None
    max_tokens: int | None = None

    async def __call__(self, messages: Sequence[Message], *, tools: Sequence[ToolSpec] = (),
                       tool_choice: str | None = None, json_reply: bool = False) -> LLMResponse:
        req = LLMRequest(messages=list(messages), tools=list(tools),
                         tool_choice=tool_choice or ("auto" if tools else None), max_tokens=self.max_tokens,
                         response_format="json" if json_reply else None,
                         metadata={"agent": self.agent, "workspace": self.workspace})
        return await self.backend.acomplete(req)


def tool_spec(name: str, model: type[BaseModel], description: str | None = None) -> ToolSpec:
    """The LLM tool of ``model`` (description: ``description`` or the model's docstring; parameters:
    its JSON schema with references inlined and titles dropped). Derived once per (name, model)."""
    return _spec(name, model, description)


@functools.lru_cache(maxsize=128)
def _spec(name: str, model: type[BaseModel], description: str | None) -> ToolSpec:
    schema = model.model_json_schema()
    defs = schema.pop("$defs", {})

    def inline(node: Any) -> Any:
        if isinstance(node, dict):
            if "$ref" in node:
                return inline(defs[node["$ref"].rsplit("/", 1)[-1]])
            return {k: inline(v) for k, v in node.items() if k != "title"}  # (no field is named "title")
        return [inline(v) for v in node] if isinstance(node, list) else node

    schema = inline(schema)
    schema.pop("description", None)
    return ToolSpec(name=name, description=" ".join((description or model.__doc__ or "").split()), parameters=schema)


@dataclass(frozen=True)
class ToolResult:
    """What a tool handler returns: the text the model sees, whether it is an error, and whether the
    conversation ends here (``stop``; :func:`converse` then returns ``value``)."""

    text: str = ""
    is_error: bool = False
    stop: bool = False
    value: Any = None


Handler = Callable[[Any], Awaitable["ToolResult | str"]]


@dataclass(frozen=True)
class Tool:
    """An agent tool: ``name``, its argument model ``args`` and ``handler(parsed_args)``; a tool
    not ``offered`` is left out of the LLM's tools but still answers a call by its name (e.g. to
    say why it is unavailable)."""

    name: str
    args: type[BaseModel]
    handler: Handler
    description: str | None = None
    offered: bool = True

    @property
    def spec(self) -> ToolSpec:
        return tool_spec(self.name, self.args, self.description)


def _invalid(name: str, exc: ValidationError) -> str:
    missing = [str(e["loc"][0]) for e in exc.errors() if e["type"] == "missing" and e["loc"]]
    if missing:
        return f"{name} needs the argument(s) {', '.join(dict.fromkeys(missing))}"
    lines = [f"{'.'.join(map(str, e['loc'])) or '(arguments)'}: {e['msg']}" for e in exc.errors()[:5]]
    return f"{name}: invalid arguments: " + "; ".join(lines)


@dataclass
class Toolbox:
    """The tools offered in one conversation, by name."""

    tools: dict[str, Tool] = field(default_factory=dict)

    @classmethod
    def of(cls, tools: Iterable[Tool]) -> "Toolbox":
        return cls({t.name: t for t in tools})

    @property
    def specs(self) -> list[ToolSpec]:
        return [t.spec for t in self.tools.values() if t.offered]

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tools.values() if t.offered]

    async def call(self, call: ToolCall) -> ToolResult:
        """Run ``call``: an unknown tool or invalid arguments are answered as tool errors."""
        tool = self.tools.get(call.name)
        if tool is None:
            return ToolResult(f"unknown tool {call.name!r}; available: {', '.join(self.names) or 'none'}",
                              is_error=True)
        try:
            args = tool.args.model_validate(call.arguments or {})
        except ValidationError as exc:
            return ToolResult(_invalid(call.name, exc), is_error=True)
        out = await tool.handler(args)
        return out if isinstance(out, ToolResult) else ToolResult(str(out))


class Transcript(BaseModel):
    """A conversation in progress (without the system prompt, which is rebuilt on every turn)."""

    messages: list[Message] = Field(default_factory=list)
    pending: list[ToolCall] = Field(default_factory=list, description="tool calls of the last turn not answered yet")
    turns: int = Field(default=0, description="LLM turns that called tools")


Reply = Callable[[LLMResponse], Awaitable[Any]]
AfterTools = Callable[[], Awaitable[Any]]


async def converse(llm: AgentLLM, system: Message, transcript: Transcript, toolbox: Toolbox | None, *,
                   on_reply: Reply, after_tools: AfterTools | None = None, tool_choice: str | None = None,
                   json_reply: bool = False) -> Any:
    """Run the conversation until ``on_reply`` (a reply without tool calls), a tool result with
    ``stop``, or ``after_tools`` (called after each answered turn, e.g. for budgets) returns
    something other than :data:`CONTINUE`; returns that. A handler that raises leaves its call
    and the later ones pending in ``transcript`` (continue by calling :func:`converse` again)."""
    box = toolbox or Toolbox()
    while True:
        if transcript.pending:
            while transcript.pending:
                call = transcript.pending[0]
                res = await box.call(call)
                transcript.messages.append(Message.tool_result(call.id, res.text, name=call.name,
                                                               is_error=res.is_error))
                transcript.pending.pop(0)
                if res.stop:
                    transcript.pending.clear()
                    return res.value
            if after_tools is not None:
                out = await after_tools()
                if out is not CONTINUE:
                    return out
            continue
        resp = await llm([system, *transcript.messages], tools=box.specs, tool_choice=tool_choice,
                         json_reply=json_reply)
        transcript.messages.append(resp.to_message())
        if resp.tool_calls:
            transcript.turns += 1
            transcript.pending = list(resp.tool_calls)
            continue
        out = await on_reply(resp)
        if out is not CONTINUE:
            return out


async def ask(llm: AgentLLM, system: str, user: str, parse: Callable[[str], Any], *, json_reply: bool = True) -> Any:
    """A single-shot agent: one request without tools, its reply text parsed by ``parse``."""

    async def done(resp: LLMResponse) -> Any:
        return parse(resp.text)

    return await converse(llm, Message.system(system), Transcript(messages=[Message.user(user)]), None,
                          on_reply=done, json_reply=json_reply)
