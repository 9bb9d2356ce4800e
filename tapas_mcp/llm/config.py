"""LLM configuration (environment variables + the ``[llm]`` section of the TOML config file)
and the backend factory.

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
import os
import tomllib
from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError

from tapas_mcp.config import _default_home
from tapas_mcp.errors import ConfigError
from tapas_mcp.llm.types import LLMBackend

__all__ = ["Provider", "LLMConfig", "load_llm_config", "make_backend", "configured", "not_configured_error", "ENV_FIELDS"]

Provider = Literal["openai", "azure", "anthropic", "sampling", "scripted"]
log = logging.getLogger("tapas_mcp.llm")

PROVIDERS = ("openai", "azure", "anthropic", "sampling", "scripted")

ENV_FIELDS: dict[str, str] = {
    "provider": "PROVIDER",
    "base_url": "BASE_URL",
    "model": "MODEL",
    "api_key": "API_KEY",
    "api_version": "API_VERSION",
    "deployment": "DEPLOYMENT",
    "temperature": "TEMPERATURE",
    "max_tokens": "MAX_TOKENS",
    "timeout_s": "TIMEOUT_S",
    "max_retries": "MAX_RETRIES",
    "retry_max_wait_s": "RETRY_MAX_WAIT_S",
    "tool_mode": "TOOL_MODE",
    "script": "SCRIPT",
}
_CONNECTION_FIELDS = ("base_url", "model", "api_key", "api_version", "deployment", "script")
_SUFFIXES = sorted(ENV_FIELDS.items(), key=lambda kv: -len(kv[1]))

NOT_CONFIGURED_MESSAGE = (
    "No LLM backend is configured, so natural-language (LLM) mode is unavailable. "
    "Configure one with environment variables: TAPAS_LLM_PROVIDER (openai | azure | anthropic | sampling), "
    "TAPAS_LLM_MODEL, TAPAS_LLM_BASE_URL (e.g. http://127.0.0.1:11434/v1 for a local Ollama) and "
    "TAPAS_LLM_API_KEY (plus TAPAS_LLM_API_VERSION for Azure), or an [llm] section in the config file. "
    "Without any LLM, use client-authored mode: pass your own Unified Planning `code` to the tools."
)


def _agent_key(agent: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in agent.strip()).lower()


class LLMConfig(BaseModel):
    """Resolved LLM settings. ``agents`` holds raw per-agent overrides; :meth:`for_agent` applies them."""

    model_config = ConfigDict(extra="forbid")

    provider: Provider | None = None
    base_url: str | None = None
    model: str | None = None
    api_key: SecretStr | None = None
    api_version: str | None = None
    deployment: str | None = None
    temperature: float = Field(default=0.0, ge=0.0, le=2.0)
    max_tokens: int | None = Field(default=None, gt=0)
    timeout_s: float = Field(default=120.0, gt=0)
    max_retries: int = Field(default=3, ge=0, le=20)
    retry_max_wait_s: float = Field(default=60.0, ge=0)
    tool_mode: Literal["auto", "native", "text"] = "auto"
    script: str | None = None
    agents: dict[str, dict[str, Any]] = Field(default_factory=dict, description="per-agent overrides (same keys)")

    @property
    def configured(self) -> bool:
        return self.provider is not None

    def for_agent(self, agent: str | None) -> "LLMConfig":
        """This config with ``agent``'s overrides applied (``None``: unchanged)."""
        if not agent:
            return self
        over = self.agents.get(_agent_key(agent))
        if not over:
            return self
        data = self.model_dump(exclude={"agents"})
        if self.api_key is not None:
            data["api_key"] = self.api_key.get_secret_value()
        new_provider = str(over.get("provider") or "").strip().lower() or None
        if new_provider and new_provider != self.provider:
            # another provider: the global endpoint, key and model do not carry over
            for k in _CONNECTION_FIELDS:
                data.pop(k, None)
            over = {**over, "provider": new_provider}
        data.update(over)
        return _validate(data, f"agent {agent!r}")

    def describe(self) -> dict[str, Any]:
        """A summary safe to report (never the key)."""
        return {
            "provider": self.provider,
            "model": self.model,
            "base_url": self.base_url,
            "api_key_set": self.api_key is not None,
            "temperature": self.temperature,
            "tool_mode": self.tool_mode,
            "agents": sorted(self.agents),
        }


def _validate(data: dict[str, Any], where: str) -> LLMConfig:
    try:
        return LLMConfig.model_validate(data)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            field = ".".join(str(p) for p in e["loc"])
            env = ENV_FIELDS.get(str(e["loc"][0]), str(e["loc"][0]).upper()) if e["loc"] else "?"
            bad = "(hidden)" if field == "api_key" else repr(e.get("input"))
            problems.append(f"{field} (TAPAS_LLM_{env}) = {bad}: {e['msg']}")
        raise ConfigError(
            f"invalid LLM configuration for {where}: " + "; ".join(problems),
            code="llm_config_invalid",
            hint=f"providers: {', '.join(PROVIDERS)}; tool modes: auto, native, text",
        ) from None


def _config_file(env: Mapping[str, str]) -> Path:
    if env.get("TAPAS_CONFIG"):
        return Path(os.path.expanduser(env["TAPAS_CONFIG"]))
    home = Path(os.path.expanduser(env["TAPAS_HOME"])) if env.get("TAPAS_HOME") else _default_home()
    return home / "config.toml"


def _file_section(env: Mapping[str, str]) -> dict[str, Any]:
    path = _config_file(env)
    if not path.is_file():
        return {}
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read config file {path}: {exc}", code="llm_config_invalid") from None
    section = data.get("llm", {})
    if not isinstance(section, dict):
        raise ConfigError(f"{path}: [llm] must be a table", code="llm_config_invalid")
    return section


def load_llm_config(env: Mapping[str, str] | None = None, file_data: Mapping[str, Any] | None = None) -> LLMConfig:
    """Build the config from ``env`` (default ``os.environ``) and the config file's ``[llm]``
    section (or ``file_data``, the contents of such a section, when given)."""
    env = dict(os.environ if env is None else env)
    section = dict(_file_section(env) if file_data is None else file_data)
    data: dict[str, Any] = {k: v for k, v in section.items() if k != "agents"}
    agents: dict[str, dict[str, Any]] = {}
    file_agents = section.get("agents", {})
    if not isinstance(file_agents, dict) or not all(isinstance(v, dict) for v in file_agents.values()):
        raise ConfigError("[llm.agents.<agent>] entries must be tables", code="llm_config_invalid")
    for name, over in file_agents.items():
        agents.setdefault(_agent_key(name), {}).update(over)
    exact = {suffix: field for field, suffix in ENV_FIELDS.items()}
    for key, value in env.items():
        if not key.startswith("TAPAS_LLM_") or value == "":
            continue
        rest = key[len("TAPAS_LLM_") :]
        if rest in exact:
            data[exact[rest]] = value
            continue
        for field, suffix in _SUFFIXES:
            if rest.endswith("_" + suffix) and len(rest) > len(suffix) + 1:
                agent = _agent_key(rest[: -len(suffix) - 1])
                agents.setdefault(agent, {})[field] = value
                break
        else:
            log.warning("ignoring unknown variable %s (known: TAPAS_LLM_{%s}[, per agent TAPAS_LLM_<AGENT>_...])",
                        key, ",".join(ENV_FIELDS.values()))
    if isinstance(data.get("provider"), str):
        data["provider"] = data["provider"].strip().lower()
    cfg = _validate({**data, "agents": agents}, "TAPAS_LLM_*")
    for name in agents:  # fail early on a bad override
        cfg.for_agent(name)
    return cfg


def not_configured_error(agent: str | None = None) -> ConfigError:
    """The ``llm_not_configured`` error (what to set, and that client-authored mode needs no LLM)."""
    return ConfigError(
        NOT_CONFIGURED_MESSAGE,
        code="llm_not_configured",
        hint="set TAPAS_LLM_PROVIDER and TAPAS_LLM_MODEL (and TAPAS_LLM_BASE_URL / TAPAS_LLM_API_KEY), or pass `code`",
        details={"agent": agent} if agent else {},
    )


def configured(env: Mapping[str, str] | None = None, agent: str | None = None) -> bool:
    """True when an LLM provider is set (globally or for ``agent``). A provider that is set but
    invalid counts as configured: :func:`make_backend` then reports what is wrong."""
    try:
        return load_llm_config(env).for_agent(agent).configured
    except ConfigError:
        e = dict(os.environ if env is None else env)
        return bool(e.get("TAPAS_LLM_PROVIDER"))


def _require(cfg: LLMConfig, field: str, why: str, agent: str | None = None) -> Any:
    value = getattr(cfg, field)
    if not value:
        var = f"TAPAS_LLM_{ENV_FIELDS[field]}"
        if agent:
            var += f" (or TAPAS_LLM_{_agent_key(agent).upper()}_{ENV_FIELDS[field]})"
        raise ConfigError(
            f"provider {cfg.provider} needs {var}: {why}",
            code="llm_config_invalid",
            hint=f"set {var}, or `{field}` in the config file's [llm] section"
            + (f" / [llm.agents.{_agent_key(agent)}]" if agent else ""),
            details={"agent": agent} if agent else {},
        )
    return value


def make_backend(
    config: LLMConfig | None = None,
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
    from tapas_mcp.llm.anthropic import AnthropicBackend
    from tapas_mcp.llm.http import RetryPolicy
    from tapas_mcp.llm.openai import AzureOpenAIBackend, OpenAIChatBackend
    from tapas_mcp.llm.sampling import SamplingBackend
    from tapas_mcp.llm.scripted import ScriptedBackend, load_script
    from tapas_mcp.llm.usage import MeteredBackend

    cfg = (config if config is not None else load_llm_config()).for_agent(agent)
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
