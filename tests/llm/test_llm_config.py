"""LLMConfig from env vars / config file, per-agent overrides, make_backend, configured()."""

from __future__ import annotations

import json

import pytest

from llm_fakes import SECRET, anthropic_reply, openai_text
from tapas_mcp.errors import ConfigError
from tapas_mcp.llm import (
    AnthropicBackend,
    AzureOpenAIBackend,
    LLMRequest,
    Message,
    MeteredBackend,
    OpenAIChatBackend,
    SamplingBackend,
    ScriptedBackend,
    UsageMeter,
    make_backend,
)
from tapas_mcp.config import llm_configured as configured, load_llm_config


def env(tmp_path, **kw) -> dict[str, str]:
    """An isolated environment: TAPAS_HOME in tmp (no config file unless written)."""
    e = {"TAPAS_HOME": str(tmp_path)}
    e.update({k: str(v) for k, v in kw.items()})
    return e


def test_defaults_and_not_configured(tmp_path):
    e = env(tmp_path)
    cfg = load_llm_config(e)
    assert cfg.provider is None and cfg.temperature == 0.0 and cfg.timeout_s == 120 and cfg.max_retries == 3
    assert not configured(e)
    with pytest.raises(ConfigError) as ei:
        make_backend(cfg, agent="domain_generator")
    err = ei.value
    assert err.code == "llm_not_configured"
    for name in ("TAPAS_LLM_PROVIDER", "TAPAS_LLM_MODEL", "TAPAS_LLM_BASE_URL", "TAPAS_LLM_API_KEY"):
        assert name in err.message
    assert "client-authored" in err.message and "`code`" in err.message
    assert err.to_info().code == "llm_not_configured"


def test_env_openai_with_per_agent_overrides(tmp_path, server):
    e = env(
        tmp_path,
        TAPAS_LLM_PROVIDER="OpenAI",
        TAPAS_LLM_BASE_URL=server.url + "/v1",
        TAPAS_LLM_MODEL="qwen-small",
        TAPAS_LLM_API_KEY=SECRET,
        TAPAS_LLM_TEMPERATURE="0.1",
        TAPAS_LLM_TIMEOUT_S="7",
        TAPAS_LLM_MAX_RETRIES="1",
        TAPAS_LLM_MAX_TOKENS="256",
        TAPAS_LLM_DOMAIN_GENERATOR_MODEL="qwen-big",
        TAPAS_LLM_DOMAIN_GENERATOR_MAX_TOKENS="1024",
        TAPAS_LLM_CRITIC_TEMPERATURE="0.7",
    )
    assert configured(e)
    cfg = load_llm_config(e)
    assert cfg.provider == "openai" and cfg.max_tokens == 256
    assert set(cfg.agents) == {"domain_generator", "critic"}
    assert SECRET not in repr(cfg) and SECRET not in json.dumps(cfg.describe()) and SECRET not in cfg.model_dump_json()
    meter = UsageMeter()
    b = make_backend(cfg, agent="domain_generator", meter=meter)
    assert isinstance(b, MeteredBackend) and isinstance(b.backend, OpenAIChatBackend)
    assert b.model == "qwen-big" and b.backend.timeout_s == 7 and b.backend.retry.max_retries == 1
    server.queue(openai_text("ok", prompt_tokens=4, completion_tokens=2), openai_text("ok2"))
    b.complete(LLMRequest(messages=[Message.user("x")]))
    body = server.requests[0].body
    assert body["model"] == "qwen-big" and body["max_tokens"] == 1024 and body["temperature"] == 0.1
    assert server.requests[0].headers["authorization"] == f"Bearer {SECRET}"
    assert meter.snapshot().agents["domain_generator"].input_tokens == 4
    critic = make_backend(cfg, agent="critic")
    critic.complete(LLMRequest(messages=[Message.user("x")]))
    assert server.requests[1].body["temperature"] == 0.7 and server.requests[1].body["model"] == "qwen-small"
    assert make_backend(cfg, agent="unknown_agent").model == "qwen-small"


def test_config_file_sections(tmp_path, server):
    (tmp_path / "config.toml").write_text(
        f"""
sandbox_mode = "off"

[llm]
provider = "anthropic"
base_url = "{server.url}"
model = "claude-a"
api_key = "{SECRET}"
max_tokens = 900

[llm.agents.goal_generator]
model = "claude-b"
temperature = 0.2
"""
    )
    e = env(tmp_path, TAPAS_LLM_MODEL="claude-env")  # env beats [llm], [llm.agents.*] beats env globals
    cfg = load_llm_config(e)
    assert cfg.provider == "anthropic" and cfg.model == "claude-env"
    b = make_backend(cfg, agent="goal-generator")
    assert isinstance(b, AnthropicBackend) and b.model == "claude-b"
    server.queue(anthropic_reply([{"type": "text", "text": "hi"}]))
    b.complete(LLMRequest(messages=[Message.user("x")]))
    r = server.requests[0]
    assert r.body["model"] == "claude-b" and r.body["max_tokens"] == 900 and r.body["temperature"] == 0.2
    assert r.headers["x-api-key"] == SECRET
    e2 = env(tmp_path, TAPAS_LLM_GOAL_GENERATOR_MODEL="claude-c")  # agent env beats agent file
    assert make_backend(load_llm_config(e2), agent="goal_generator").model == "claude-c"


def test_explicit_config_path_and_file_data(tmp_path):
    p = tmp_path / "elsewhere.toml"
    p.write_text('[llm]\nprovider = "azure"\nbase_url = "https://r.openai.azure.com"\nmodel = "dep"\napi_key = "k"\n')
    cfg = load_llm_config({"TAPAS_CONFIG": str(p), "TAPAS_LLM_API_VERSION": "2025-01-01-preview"})
    b = make_backend(cfg)
    assert isinstance(b, AzureOpenAIBackend) and b.api_version == "2025-01-01-preview" and b.deployment == "dep"
    assert "/openai/deployments/dep/chat/completions?api-version=2025-01-01-preview" in b._url()
    cfg2 = load_llm_config(env(tmp_path), file_data={"provider": "openai", "model": "m", "agents": {"critic": {"model": "m2"}}})
    assert make_backend(cfg2, agent="critic").model == "m2"
    assert make_backend(cfg2).base_url == "https://api.openai.com/v1"


def test_invalid_configs(tmp_path):
    with pytest.raises(ConfigError) as ei:
        load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="gemini"))
    assert ei.value.code == "llm_config_invalid" and "TAPAS_LLM_PROVIDER" in ei.value.message
    assert configured(env(tmp_path, TAPAS_LLM_PROVIDER="gemini"))  # set but wrong: make_backend explains
    with pytest.raises(ConfigError, match="TAPAS_LLM_TEMPERATURE"):
        load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="openai", TAPAS_LLM_TEMPERATURE="hot"))
    with pytest.raises(ConfigError, match="CRITIC|critic"):
        load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="openai", TAPAS_LLM_CRITIC_MAX_RETRIES="-2"))
    with pytest.raises(ConfigError) as ei:
        make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="openai")))
    assert ei.value.code == "llm_config_invalid" and "TAPAS_LLM_MODEL" in ei.value.message
    with pytest.raises(ConfigError, match="TAPAS_LLM_API_KEY"):
        make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="anthropic", TAPAS_LLM_MODEL="c")))
    with pytest.raises(ConfigError, match="TAPAS_LLM_BASE_URL"):
        make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="azure", TAPAS_LLM_MODEL="d", TAPAS_LLM_API_KEY="k")))
    with pytest.raises(ConfigError, match="TAPAS_LLM_TOOL_MODE"):
        load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="openai", TAPAS_LLM_TOOL_MODE="telepathy"))
    with pytest.raises(ConfigError) as ei:
        load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="openai", TAPAS_LLM_API_KEY=SECRET, TAPAS_LLM_TIMEOUT_S="0"))
    assert SECRET not in str(ei.value) and SECRET not in json.dumps(ei.value.details)


def test_sampling_and_scripted_providers(tmp_path):
    e = env(tmp_path, TAPAS_LLM_PROVIDER="sampling")
    with pytest.raises(ConfigError) as ei:
        make_backend(load_llm_config(e))
    assert ei.value.code == "llm_sampling_unavailable"

    async def bridge(req):
        return "x"

    assert isinstance(make_backend(load_llm_config(e), sampling_bridge=bridge), SamplingBackend)

    script = tmp_path / "script.json"
    script.write_text(json.dumps(["hello", {"text": "", "tool_calls": [{"name": "missing_objects", "arguments": {"object_type": "b"}}]}]))
    b = make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="scripted", TAPAS_LLM_SCRIPT=str(script))))
    assert isinstance(b, ScriptedBackend)
    assert b.complete(LLMRequest(messages=[Message.user("x")])).text == "hello"
    assert b.complete(LLMRequest(messages=[Message.user("x")])).tool_calls[0].name == "missing_objects"
    with pytest.raises(ConfigError, match="TAPAS_LLM_SCRIPT"):
        make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="scripted")))
    injected = make_backend(load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDER="scripted")), script=["hi"])
    assert injected.complete(LLMRequest(messages=[Message.user("x")])).text == "hi"


def test_layer_imports_no_mcp():
    import subprocess
    import sys

    code = "import sys, tapas_mcp.llm; bad = [m for m in sys.modules if m == 'mcp' or m.startswith('mcp.')]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
    assert out.stdout.strip() == "[]"


def test_agent_with_other_provider_does_not_inherit_endpoint(tmp_path):
    e = env(
        tmp_path,
        TAPAS_LLM_PROVIDER="openai",
        TAPAS_LLM_BASE_URL="http://127.0.0.1:11434/v1",
        TAPAS_LLM_MODEL="qwen",
        TAPAS_LLM_API_KEY="ollama-key",
        TAPAS_LLM_TEMPERATURE="0.2",
        TAPAS_LLM_CRITIC_PROVIDER="anthropic",
        TAPAS_LLM_CRITIC_MODEL="claude-x",
        TAPAS_LLM_CRITIC_API_KEY="anthropic-key",
    )
    cfg = load_llm_config(e)
    critic = cfg.for_agent("critic")
    assert critic.provider == "anthropic" and critic.base_url is None and critic.model == "claude-x"
    assert critic.api_key.get_secret_value() == "anthropic-key" and critic.temperature == 0.2
    b = make_backend(cfg, agent="critic")
    assert isinstance(b, AnthropicBackend) and b.base_url == "https://api.anthropic.com"
    with pytest.raises(ConfigError, match="TAPAS_LLM_CRITIC_MODEL"):
        make_backend(load_llm_config({**e, "TAPAS_LLM_CRITIC_MODEL": ""}), agent="critic")


def test_unknown_llm_variable_is_warned(tmp_path, caplog):
    cfg = load_llm_config(env(tmp_path, TAPAS_LLM_PROVIDR="openai"))
    assert cfg.provider is None and "TAPAS_LLM_PROVIDR" in caplog.text
