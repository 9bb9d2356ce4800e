"""Provider-neutral request / response models and the :class:`LLMBackend` protocol.

Every backend (OpenAI-compatible, Azure OpenAI, Anthropic, MCP sampling, scripted) speaks these
models; agents never see a provider's wire format.

A conversation is a list of :class:`Message`. An assistant turn that calls tools carries
``tool_calls``; the caller answers each call with a ``tool`` message whose ``tool_call_id`` is the
call's ``id``::

    req = LLMRequest(messages=[Message.system("..."), Message.user("...")], tools=[ToolSpec(...)])
    resp = backend.complete(req)
    history = req.messages + [resp.to_message()]
    for call in resp.tool_calls:
        history.append(Message.tool_result(call.id, "result text", name=call.name))
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "Role",
    "FinishReason",
    "ToolCall",
    "ToolSpec",
    "Message",
    "LLMRequest",
    "Usage",
    "LLMResponse",
    "LLMBackend",
]

Role = Literal["system", "user", "assistant", "tool"]
FinishReason = Literal["stop", "length", "tool_calls", "content_filter", "other"]

_TOOL_CHOICE_MODES = ("auto", "none", "required")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ToolCall(_Model):
    """One tool call requested by the model; ``arguments`` is already decoded JSON."""

    id: str = Field(description="provider call id; answer it with Message.tool_result(id, ...)")
    name: str
    arguments: dict[str, Any] = Field(default_factory=dict)


class ToolSpec(_Model):
    """A tool the model may call: name, description and a JSON-schema object for its arguments."""

    name: str = Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$")
    description: str = ""
    parameters: dict[str, Any] = Field(
        default_factory=lambda: {"type": "object", "properties": {}},
        description="JSON schema of the arguments object",
    )


class Message(_Model):
    """One conversation turn.

    * ``system`` / ``user``: ``content`` only.
    * ``assistant``: ``content`` and/or ``tool_calls``.
    * ``tool``: the result of one tool call: ``tool_call_id`` (required), ``content``, optional
      ``name`` (the tool's name) and ``is_error``.
    """

    role: Role
    content: str = ""
    tool_calls: list[ToolCall] = Field(default_factory=list)
    tool_call_id: str | None = None
    name: str | None = None
    is_error: bool = False

    @model_validator(mode="after")
    def _check_role_fields(self) -> "Message":
        if self.role == "tool" and not self.tool_call_id:
            raise ValueError("a 'tool' message needs the tool_call_id of the call it answers")
        if self.tool_calls and self.role != "assistant":
            raise ValueError("only 'assistant' messages carry tool_calls")
        return self

    @classmethod
    def system(cls, content: str) -> "Message":
        return cls(role="system", content=content)

    @classmethod
    def user(cls, content: str) -> "Message":
        return cls(role="user", content=content)

    @classmethod
    def assistant(cls, content: str = "", tool_calls: list[ToolCall] | None = None) -> "Message":
        return cls(role="assistant", content=content, tool_calls=list(tool_calls or []))

    @classmethod
    def tool_result(cls, tool_call_id: str, content: str, *, name: str | None = None, is_error: bool = False) -> "Message":
        return cls(role="tool", tool_call_id=tool_call_id, content=content, name=name, is_error=is_error)


class LLMRequest(_Model):
    """What an agent asks a model.

    ``tool_choice``: ``None``/``"auto"`` (model decides), ``"none"`` (no tool calls),
    ``"required"`` (must call some tool) or a tool name (must call that tool).
    ``response_format="json"`` asks for a single JSON object (OpenAI ``json_object`` mode; an
    instruction elsewhere). ``metadata["agent"]`` names the calling agent (accounting, per-agent
    configuration, logs).
    """

    messages: list[Message] = Field(min_length=1)
    tools: list[ToolSpec] = Field(default_factory=list)
    tool_choice: str | None = None
    temperature: float | None = Field(
        default=None, ge=0.0, le=2.0, description="None: the backend's configured temperature (TAPAS_LLM_TEMPERATURE, default 0.0)"
    )
    max_tokens: int | None = Field(default=None, gt=0)
    response_format: Literal["text", "json"] | None = None
    metadata: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _check_tool_choice(self) -> "LLMRequest":
        names = [t.name for t in self.tools]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate tool names: {names}")
        choice = self.tool_choice
        if choice is None or choice in ("auto", "none"):
            return self
        if not self.tools:
            raise ValueError(f"tool_choice={choice!r} needs at least one tool")
        if choice != "required" and choice not in names:
            raise ValueError(f"tool_choice {choice!r} is neither {_TOOL_CHOICE_MODES} nor a tool name ({names})")
        return self

    @property
    def agent(self) -> str | None:
        """The calling agent's name (``metadata["agent"]``), if given."""
        value = self.metadata.get("agent")
        return str(value) if value else None

    def system_text(self) -> str:
        """All system messages joined by blank lines."""
        return "\n\n".join(m.content for m in self.messages if m.role == "system" and m.content)


class Usage(_Model):
    """Token usage of one call. ``estimated`` is true when the provider reported none (chars/4)."""

    input_tokens: int = 0
    output_tokens: int = 0
    estimated: bool = False

    @property
    def total_tokens(self) -> int:
        return self.input_tokens + self.output_tokens


class LLMResponse(_Model):
    """A model reply normalised across providers."""

    text: str = ""
    tool_calls: list[ToolCall] = Field(default_factory=list)
    finish_reason: FinishReason = "stop"
    usage: Usage = Field(default_factory=Usage)
    latency_s: float = Field(default=0.0, description="wall time of the call, retries included")
    model: str = ""
    provider: str = ""
    raw_id: str | None = Field(default=None, description="the provider's response id")
    attempts: int = Field(default=1, description="HTTP attempts made (1 = no retry)")

    def to_message(self) -> Message:
        """This reply as the assistant turn to append to the conversation."""
        return Message.assistant(self.text, self.tool_calls)


@runtime_checkable
class LLMBackend(Protocol):
    """The one interface agents use. Implementations must be safe to share between threads."""

    provider: str
    model: str

    def complete(self, request: LLMRequest) -> LLMResponse:
        """Blocking call."""
        ...

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        """Async call (cancellation aborts the HTTP request)."""
        ...
