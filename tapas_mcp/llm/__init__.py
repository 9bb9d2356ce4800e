"""LLM layer: one small interface (:class:`LLMBackend`) and its backends.

* :class:`OpenAIChatBackend` - OpenAI-compatible ``/chat/completions`` (OpenAI, vLLM, Ollama,
  llama.cpp, LM Studio, LiteLLM, OpenRouter), native or JSON-in-text tool calling;
* :class:`AzureOpenAIBackend` - Azure OpenAI deployments (``api-key``, ``api-version``);
* :class:`AnthropicBackend` - Anthropic Messages (``tool_use`` / ``tool_result`` blocks);
* :class:`SamplingBackend` - MCP client sampling through an injected :class:`SamplingBridge`;
* :class:`ScriptedBackend` - deterministic replies for tests (never the default).

Build one from an :class:`LLMConfig` (the settings' ``llm`` section) with :func:`make_backend` (see
:mod:`tapas_mcp.llm.config` for the ``TAPAS_LLM_*`` variables); account for calls with
:class:`UsageMeter`. This package imports only config/errors/results, httpx and pydantic (never
``mcp``).
"""

from tapas_mcp.llm.anthropic import AnthropicBackend
from tapas_mcp.llm.config import LLMConfig, make_backend, not_configured_error
from tapas_mcp.llm.exceptions import (
    LLMAuthError,
    LLMBadRequest,
    LLMBadResponse,
    LLMError,
    LLMModelNotFound,
    LLMScriptExhausted,
    LLMTimeout,
    LLMUnavailable,
)
from tapas_mcp.llm.http import HTTPBackend, RetryPolicy
from tapas_mcp.llm.openai import AzureOpenAIBackend, OpenAIChatBackend
from tapas_mcp.llm.sampling import SamplingBackend, SamplingBridge, SamplingMessage, SamplingRequest, SamplingResult
from tapas_mcp.llm.scripted import ScriptedBackend, tool_call, tool_reply
from tapas_mcp.llm.texttools import parse_tool_reply, render_tool_prompt
from tapas_mcp.llm.types import LLMBackend, LLMRequest, LLMResponse, Message, ToolCall, ToolSpec, Usage
from tapas_mcp.llm.usage import AgentUsage, MeteredBackend, UsageMeter, UsageSnapshot

__all__ = [
    "LLMBackend",
    "LLMRequest",
    "LLMResponse",
    "Message",
    "ToolCall",
    "ToolSpec",
    "Usage",
    "HTTPBackend",
    "RetryPolicy",
    "OpenAIChatBackend",
    "AzureOpenAIBackend",
    "AnthropicBackend",
    "SamplingBackend",
    "SamplingBridge",
    "SamplingMessage",
    "SamplingRequest",
    "SamplingResult",
    "ScriptedBackend",
    "tool_call",
    "tool_reply",
    "parse_tool_reply",
    "render_tool_prompt",
    "LLMConfig",
    "make_backend",
    "not_configured_error",
    "UsageMeter",
    "UsageSnapshot",
    "AgentUsage",
    "MeteredBackend",
    "LLMError",
    "LLMAuthError",
    "LLMModelNotFound",
    "LLMBadRequest",
    "LLMBadResponse",
    "LLMUnavailable",
    "LLMTimeout",
    "LLMScriptExhausted",
]
