"""The backend factory over an :class:`~tapas_mcp.config.LLMConfig` (read by
:mod:`tapas_mcp.config` from environment variables and the ``[llm]`` section of the TOML config
file: :func:`tapas_mcp.config.load_llm_config`; nothing here reads the environment).

==============================  =====================================================  ==========
variable                        meaning                                                default
==============================  =====================================================  ==========
TAPAS_LLM_PROVIDER              ``openai``, ``azure``, ``anthropic``, ``sampling``,    (none: no
                                ``scripted``                                           LLM mode)
TAPAS_LLM_BASE_URL              API root, e.g. ``http://127.0.0.1:11434/v1``;          openai:
                                Azure: ``https://<resource>.openai.azure.com``         api.openai.com/v1,
                                                                                       anthropic:
                                                                                       api.anthropic.com
TAPAS_LLM_MODEL                 model name (Azure: the deployment name)                (required)
TAPAS_LLM_API_KEY               key: ``Authorization: Bearer`` (openai), ``api-key``   (none)
                                (azure), ``x-api-key`` (anthropic)
TAPAS_LLM_API_VERSION           Azure ``api-version``                                  2024-10-21
TAPAS_LLM_DEPLOYMENT            Azure deployment, when it differs from the model       = model
TAPAS_LLM_TEMPERATURE           sampling temperature                                   0.0
TAPAS_LLM_MAX_TOKENS            default max output tokens                              (openai: server
                                                                                       default; others 4096)
TAPAS_LLM_TIMEOUT_S             per-call timeout (each attempt)                        120
TAPAS_LLM_MAX_RETRIES           retries on 429 / 5xx / timeouts / connection errors    3
TAPAS_LLM_RETRY_MAX_WAIT_S      cap on the total time spent waiting between retries    60
TAPAS_LLM_TOOL_MODE             ``auto``, ``native`` or ``text`` (JSON-in-text tools)  auto
TAPAS_LLM_SCRIPT                scripted provider: JSON file of replies                (none)
==============================  =====================================================  ==========

Per-agent overrides: ``TAPAS_LLM_<AGENT>_<NAME>`` (e.g. ``TAPAS_LLM_CRITIC_MODEL``,
``TAPAS_LLM_DOMAIN_GENERATOR_TEMPERATURE``) or the config file::

    [llm]
    provider = "openai"
    base_url = "http://127.0.0.1:11434/v1"
    model = "qwen2.5-coder:14b"

    [llm.agents.domain_generator]
    model = "qwen2.5-coder:32b"
    temperature = 0.2

Precedence, lowest first: defaults < file ``[llm]`` < ``TAPAS_LLM_*`` < file
``[llm.agents.<agent>]`` < ``TAPAS_LLM_<AGENT>_*``. An agent whose override names another
provider does not inherit the global base URL, key, model, API version, deployment or script.
"""

from __future__ import annotations

import logging
from typing import Any

from tapas_mcp.config import LLM_FIELDS, PROVIDERS, LLMConfig, Provider, agent_key
from tapas_mcp.errors import ConfigError
from tapas_mcp.llm.anthropic import AnthropicBackend
from tapas_mcp.llm.http import RetryPolicy
from tapas_mcp.llm.openai import AzureOpenAIBackend, OpenAIChatBackend
from tapas_mcp.llm.sampling import SamplingBackend
from tapas_mcp.llm.scripted import ScriptedBackend, load_script
from tapas_mcp.llm.types import LLMBackend
from tapas_mcp.llm.usage import MeteredBackend

__all__ = ["Provider", "LLMConfig", "make_backend", "not_configured_error", "ENV_FIELDS"]

log = logging.getLogger("tapas_mcp.llm")

ENV_FIELDS: dict[str, str] = {f: f.upper() for f in LLM_FIELDS}  # field -> TAPAS_LLM_<suffix>
__all__ += ["PROVIDERS"]

NOT_CONFIGURED_MESSAGE = (
    "No LLM backend is configured, so natural-language (LLM) mode is unavailable. "
    "Configure one with environment variables: TAPAS_LLM_PROVIDER (openai | azure | anthropic | sampling), "
    "TAPAS_LLM_MODEL, TAPAS_LLM_BASE_URL (e.g. http://127.0.0.1:11434/v1 for a local Ollama) and "
    "TAPAS_LLM_API_KEY (plus TAPAS_LLM_API_VERSION for Azure), or an [llm] section in the config file. "
    "Without any LLM, use client-authored mode: pass your own Unified Planning `code` to the tools."
)


def not_configured_error(agent: str | None = None) -> ConfigError:
    """The ``llm_not_configured`` error (what to set, and that client-authored mode needs no LLM)."""
    return ConfigError(
        NOT_CONFIGURED_MESSAGE,
        code="llm_not_configured",
        hint="set TAPAS_LLM_PROVIDER and TAPAS_LLM_MODEL (and TAPAS_LLM_BASE_URL / TAPAS_LLM_API_KEY), or pass `code`",
        details={"agent": agent} if agent else {},
    )


def _require(cfg: LLMConfig, field: str, why: str, agent: str | None = None) -> Any:
    value = getattr(cfg, field)
    if not value:
        var = f"TAPAS_LLM_{ENV_FIELDS[field]}"
        if agent:
            var += f" (or TAPAS_LLM_{agent_key(agent).upper()}_{ENV_FIELDS[field]})"
        raise ConfigError(
            f"provider {cfg.provider} needs {var}: {why}",
            code="llm_config_invalid",
            hint=f"set {var}, or `{field}` in the config file's [llm] section"
            + (f" / [llm.agents.{agent_key(agent)}]" if agent else ""),
            details={"agent": agent} if agent else {},
        )
    return value


def make_backend(
    config: LLMConfig,
    agent: str | None = None,
    *,
    meter: Any = None,
    sampling_bridge: Any = None,
    sampling_loop: Any = None,
    script: Any = None,
    transport: Any = None,
    async_transport: Any = None,
) -> LLMBackend:
    """The backend for ``agent`` (its overrides applied), wrapped in a
    :class:`~tapas_mcp.llm.usage.MeteredBackend` when ``meter`` is given.

    ``sampling_bridge`` (+ ``sampling_loop``) serve provider ``sampling``; ``script`` (replies or a
    function) serves ``scripted`` (else ``TAPAS_LLM_SCRIPT``). ``transport``/``async_transport``
    are httpx transports (tests). Raises ``ConfigError`` ``llm_not_configured`` when no provider is
    set, ``llm_config_invalid`` when a required setting is missing or wrong.
    """
    cfg = config.for_agent(agent)
    if cfg.provider is None:
        raise not_configured_error(agent)
    key = cfg.api_key.get_secret_value() if cfg.api_key else None
    http_kwargs: dict[str, Any] = dict(
        api_key=key,
        timeout_s=cfg.timeout_s,
        temperature=cfg.temperature,
        retry=RetryPolicy(max_retries=cfg.max_retries, max_total_wait_s=cfg.retry_max_wait_s),
        transport=transport,
        async_transport=async_transport,
    )
    backend: Any
    if cfg.provider == "openai":
        backend = OpenAIChatBackend(
            model=_require(cfg, "model", "the model name", agent),
            base_url=cfg.base_url or "https://api.openai.com/v1",
            tool_mode=cfg.tool_mode,
            default_max_tokens=cfg.max_tokens,
            **http_kwargs,
        )
    elif cfg.provider == "azure":
        backend = AzureOpenAIBackend(
            model=_require(cfg, "model", "the deployment name", agent),
            base_url=_require(cfg, "base_url", "https://<resource>.openai.azure.com", agent),
            api_version=cfg.api_version or "2024-10-21",
            deployment=cfg.deployment,
            tool_mode=cfg.tool_mode,
            default_max_tokens=cfg.max_tokens,
            **http_kwargs,
        )
        _require(cfg, "api_key", "the Azure resource key", agent)
    elif cfg.provider == "anthropic":
        _require(cfg, "api_key", "an Anthropic API key", agent)
        backend = AnthropicBackend(
            model=_require(cfg, "model", "e.g. claude-sonnet-4-5", agent),
            base_url=cfg.base_url or "https://api.anthropic.com",
            default_max_tokens=cfg.max_tokens,
            **http_kwargs,
        )
    elif cfg.provider == "sampling":
        if sampling_bridge is None:
            raise ConfigError(
                "TAPAS_LLM_PROVIDER=sampling needs an MCP client that supports sampling, and none is connected",
                code="llm_sampling_unavailable",
                hint="configure an HTTP backend (openai, azure, anthropic), or use client-authored mode (pass `code`)",
            )
        backend = SamplingBackend(
            sampling_bridge,
            model_hint=cfg.model,
            default_max_tokens=cfg.max_tokens or 4096,
            timeout_s=cfg.timeout_s,
            temperature=cfg.temperature,
            loop=sampling_loop,
        )
    else:  # scripted
        if script is None:
            path = _require(cfg, "script", "a JSON file of scripted replies", agent)
            try:
                script = load_script(path)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"cannot load TAPAS_LLM_SCRIPT {path}: {exc}", code="llm_config_invalid") from None
        backend = ScriptedBackend(script, model=cfg.model or "scripted")
    if meter is not None:
        backend = MeteredBackend(backend, meter, agent=agent)
    return backend
