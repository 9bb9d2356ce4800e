"""One settings tree: every documented key in config.toml (flat or in tables), precedence
defaults < file < env < overrides, unknown keys named with the closest known one, `tapas-mcp config`
with sources and redacted secrets, and the settings reaching the modules that used to read env."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from mcp import Client

from tapas_mcp.config import KEYS, AgentSettings, describe_settings, load_settings
from tapas_mcp.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
SECRETS = {"llm_api_key": "sk-file-secret-123", "chroma_token": "chroma-secret-456", "http_token": "http-secret-789",
           "http_state_key": "state-key-secret-111-" + "k" * 16,
           "db_url": "postgresql://tapas:db-secret-000@127.0.0.1:1/tapas"}


def _every_key(tmp: Path) -> dict[str, object]:
    """A non-default, valid value for every key (what a user may put in config.toml)."""
    (tmp / "script.json").write_text("[]")
    values: dict[str, object] = {
        "home": str(tmp / "home-from-file"), "db_url": SECRETS["db_url"],
        "sandbox_mode": "best_effort", "sandbox_workers": 1, "sandbox_cpu_s": 5, "sandbox_wall_s": 9.5,
        "sandbox_memory_mb": 900, "planner_timeout_s": 30, "planner_memory_mb": 2048, "max_code_bytes": 150000,
        "max_pddl_bytes": 1500000, "max_concurrency": 3, "log": "info", "domain_updates": "auto",
        "llmp_data": str(tmp / "llmp"),
        "agent_tau": 0.9, "agent_max_iterations": 4, "agent_max_fix_attempts": 2, "agent_recursion_limit": 5,
        "agent_max_tool_turns": 6, "agent_ask": "never", "agent_intent_check": 0,
        "memory_threshold": 0.45, "memory_agents": "goal_generator,initial_state_generator",
        "memory_collection": "mine",
        "chroma_url": "http://127.0.0.1:1", "chroma_token": SECRETS["chroma_token"],
        "embedding_model": str(tmp / "model.onnx"), "embedding_tokenizer": str(tmp / "tokenizer.json"),
        "http_host": "127.0.0.2", "http_port": 9999, "http_token": SECRETS["http_token"], "http_allowed_hosts": "lab-host",
        "http_stateless": True, "http_state_key": SECRETS["http_state_key"], "http_tokens": str(tmp / "tokens.txt"),
        "llm_provider": "scripted", "llm_base_url": "http://127.0.0.1:2/v1", "llm_model": "m-file",
        "llm_api_key": SECRETS["llm_api_key"], "llm_api_version": "2025-01-01", "llm_deployment": "dep",
        "llm_temperature": 0.2, "llm_max_tokens": 512, "llm_timeout_s": 30, "llm_max_retries": 1,
        "llm_retry_max_wait_s": 5, "llm_tool_mode": "text", "llm_script": str(tmp / "script.json"),
        "llm_critic_model": "critic-model",
    }
    assert set(KEYS) <= set(values), f"the test misses {set(KEYS) - set(values)}"
    return values


def _toml(values: dict[str, object]) -> str:
    return "".join(f"{k} = {json.dumps(v)}\n" for k, v in values.items())


def _get(settings, name: str):
    key = KEYS[name]
    return getattr(settings, key.attr) if key.section is None else getattr(getattr(settings, key.section), key.attr)


def test_every_key_in_the_file_is_accepted_and_applied(tmp_path):
    values = _every_key(tmp_path)
    (tmp_path / "config.toml").write_text(_toml(values))
    s = load_settings(env={"TAPAS_CONFIG": str(tmp_path / "config.toml")})
    for name, key in KEYS.items():
        assert s.source(name) == "file", name
        got = _get(s, name)
        got = got.get_secret_value() if hasattr(got, "get_secret_value") else got
        want = values[name]
        if isinstance(got, tuple):
            got = ",".join(got)
        elif isinstance(got, Path):
            got = str(got)
        assert got == want, name
    assert s.llm.for_agent("critic").model == "critic-model" and s.source("llm_critic_model") == "file"
    assert s.home == tmp_path / "home-from-file"


def test_tables_mean_the_same_keys_and_the_readme_example_works(tmp_path):
    (tmp_path / "config.toml").write_text(
        "agent_tau = 0.9\n"  # the example of issue 13, refused before
        "[sandbox]\nmode = \"off\"\nwall_s = 7.5\n"
        "[memory]\nagents = [\"critic\", \"goal_generator\"]\n"
        "[llm]\nprovider = \"openai\"\nmodel = \"m\"\n[llm.agents.domain_generator]\nmodel = \"big\"\ntemperature = 0.3\n")
    s = load_settings(env={"TAPAS_HOME": str(tmp_path)})
    assert s.agent.tau == 0.9 and s.sandbox_mode == "off" and s.sandbox_wall_s == 7.5
    assert s.memory.agents == ("critic", "goal_generator")
    dg = s.llm.for_agent("domain_generator")
    assert (dg.provider, dg.model, dg.temperature) == ("openai", "big", 0.3)
    assert s.source("llm_domain_generator_temperature") == "file" and s.source("agent_max_iterations") == "default"


def test_precedence_defaults_file_env_overrides(tmp_path):
    (tmp_path / "config.toml").write_text("agent_tau = 0.9\nmemory_threshold = 0.4\nsandbox_workers = 3\n")
    env = {"TAPAS_HOME": str(tmp_path), "TAPAS_AGENT_TAU": "0.7", "TAPAS_SANDBOX_WORKERS": "5", "TAPAS_MEMORY_AGENTS": "none"}
    s = load_settings(env=env, sandbox_workers=1)
    assert (s.agent.tau, s.source("agent_tau")) == (0.7, "env")
    assert (s.memory.threshold, s.source("memory_threshold")) == (0.4, "file")
    assert (s.sandbox_workers, s.source("sandbox_workers")) == (1, "override")
    assert (s.max_concurrency, s.source("max_concurrency")) == (4, "default")
    assert s.memory.agents == () and s.source("home") == "env"
    # sections can be replaced whole
    s2 = load_settings(env=env, agent=AgentSettings(tau=0.5))
    assert s2.agent.tau == 0.5 and s2.source("agent_tau") == "override"


@pytest.mark.parametrize("text, bad, near", [
    ("agent_tua = 0.9\n", "agent_tua", "agent_tau"),
    ("tau = 0.9\n", "tau", "agent_tau"),
    ("[agent]\nmax_iteration = 2\n", "agent_max_iteration", "agent_max_iterations"),
    ("[llm]\nprovidr = \"openai\"\n", "llm_providr", "llm_provider"),
    ("sandbox_wal_s = 3\n", "sandbox_wal_s", "sandbox_wall_s"),
])
def test_unknown_key_names_the_closest_known_one(tmp_path, text, bad, near):
    (tmp_path / "config.toml").write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_settings(env={"TAPAS_HOME": str(tmp_path)})
    assert repr(bad) in ei.value.message and f"did you mean {near!r}" in ei.value.message
    assert str(tmp_path / "config.toml") in ei.value.message


@pytest.mark.parametrize("env, words", [
    ({"TAPAS_AGENT_TAU": "1.5"}, ["agent_tau", "TAPAS_AGENT_TAU", "[0, 1]"]),
    ({"TAPAS_MEMORY_THRESHOLD": "high"}, ["memory_threshold", "float"]),
    ({"TAPAS_HTTP_PORT": "70000"}, ["http_port"]),
    ({"TAPAS_LOG": "loud"}, ["TAPAS_LOG", "warning, info, debug"]),
    ({"TAPAS_MEMORY_COLLECTION": "c1"}, ["memory_collection", "3-512"]),
])
def test_bad_values_are_clear_errors(tmp_path, env, words):
    with pytest.raises(ConfigError) as ei:
        load_settings(env={"TAPAS_HOME": str(tmp_path), **env})
    for w in words:
        assert w in ei.value.message


def test_settings_reach_the_modules_that_read_the_environment_before(tmp_path, monkeypatch):
    from tapas_mcp.memory.store import MemoryStore
    from tapas_mcp.ops.runtime import Runtime

    for var in [v for v in os.environ if v.startswith("TAPAS_")]:
        monkeypatch.delenv(var)
    (tmp_path / "config.toml").write_text(
        "agent_tau = 0.9\nagent_max_iterations = 5\nmemory_threshold = 0.55\nmemory_collection = \"mem_c1\"\n"
        "sandbox_workers = 1\nllm_provider = \"scripted\"\n")
    s = load_settings(env={"TAPAS_HOME": str(tmp_path)})
    rt = Runtime.open(s)
    try:
        services = rt.llm  # the LLM services of a runtime come from its settings, not os.environ
        assert (services.options.tau, services.options.max_iterations) == (0.9, 5) and services.configured
    finally:
        rt.close()
    store = MemoryStore(s)
    assert (store.threshold, store.collection_name, store.path) == (0.55, "mem_c1", tmp_path / "chroma")


@pytest.mark.anyio
@pytest.mark.parametrize("anyio_backend", ["asyncio"])
async def test_a_config_with_every_key_starts_the_server(tmp_path, anyio_backend):
    from tapas_mcp.server import build_server

    values = _every_key(tmp_path)
    values.update(sandbox_mode="strict", home=str(tmp_path / "home"))
    values.pop("db_url")  # the store opens at start: nothing listens there (tests/workspaces/test_ws_postgres.py)
    (tmp_path / "config.toml").write_text(_toml(values))
    s = load_settings(env={"TAPAS_CONFIG": str(tmp_path / "config.toml")})
    async with Client(build_server(s)) as client:
        tools = await client.list_tools()
        names = {t.name for t in tools.tools}
        assert {"solve", "validate_plan", "generate_domain"} <= names
        listing = await client.read_resource("tapas://workspaces")
        assert json.loads(listing.contents[0].text) == [] or "workspaces" in listing.contents[0].text


def test_config_command_prints_values_sources_and_hides_secrets(tmp_path):
    values = _every_key(tmp_path)
    del values["home"]
    values.pop("agent_tau")
    (tmp_path / "config.toml").write_text(_toml(values))
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update(TAPAS_HOME=str(tmp_path), TAPAS_AGENT_TAU="0.66", TAPAS_LLM_MODEL="m-env")
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "config"], capture_output=True, text=True, timeout=120,
                         env=env, stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    for secret in SECRETS.values():
        assert secret not in out.stdout and secret not in out.stderr
    lines = {ln.split()[0]: ln.split() for ln in out.stdout.splitlines() if ln and not ln.startswith("#")}
    assert set(KEYS) <= set(lines)
    assert lines["agent_tau"][1:3] == ["0.66", "env"] and lines["llm_model"][1:3] == ['"m-env"', "env"]
    assert lines["home"][2] == "env" and lines["sandbox_cpu_s"][1:3] == ["5", "file"]
    assert lines["llm_api_key"][1:3] == ['"***"', "file"] and lines["http_token"][2] == "file"
    assert lines["llm_critic_model"][1:3] == ['"critic-model"', "file"]
    assert f"config file: {tmp_path / 'config.toml'} (found)" in out.stdout
    js = subprocess.run([sys.executable, "-m", "tapas_mcp", "config", "--json"], capture_output=True, text=True,
                        timeout=120, env=env, stdin=subprocess.DEVNULL, cwd=tmp_path)
    rows = {r["key"]: r for r in json.loads(js.stdout)["settings"]}
    assert rows["memory_threshold"] == {**rows["memory_threshold"], "value": 0.45, "source": "file"}
    assert rows["chroma_token"]["value"] == "***"
    # a broken file: exit 2 and the message, nothing on stdout
    (tmp_path / "config.toml").write_text("agent_tua = 1\n")
    bad = subprocess.run([sys.executable, "-m", "tapas_mcp", "config"], capture_output=True, text=True, timeout=120,
                         env=env, stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stdout == "" and "did you mean 'agent_tau'" in bad.stderr


def test_readme_documents_every_key():
    text = (REPO / "README.md").read_text()
    section = text.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    documented = set(re.findall(r"`(TAPAS_[A-Z_]+)`", section))
    known = {k.env for k in KEYS.values()} | {"TAPAS_CONFIG"}
    assert {k.env for k in KEYS.values()} <= documented, sorted({k.env for k in KEYS.values()} - documented)
    assert documented - {"TAPAS_LLM_CRITIC_MODEL"} <= known, sorted(documented - known)  # + the per-agent example


def test_describe_settings_lists_per_agent_overrides_and_redacts(tmp_path):
    s = load_settings(env={"TAPAS_HOME": str(tmp_path), "TAPAS_LLM_PROVIDER": "openai",
                           "TAPAS_LLM_CRITIC_API_KEY": "per-agent-secret"})
    rows = {r["key"]: r for r in describe_settings(s)}
    assert rows["llm_critic_api_key"]["value"] == "***" and rows["llm_critic_api_key"]["source"] == "env"
    assert "per-agent-secret" not in json.dumps(list(rows.values()))
