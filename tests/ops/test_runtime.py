"""ops.runtime.LLMServices: the agents' options arrive with the settings (one AgentSettings)."""

from __future__ import annotations

import pytest

from tapas_mcp.config import AgentSettings, load_settings
from tapas_mcp.errors import ConfigError
from tapas_mcp.ops.runtime import LLMServices


def test_options_come_from_the_settings_given(tmp_path):
    s = load_settings(env={"TAPAS_AGENT_TAU": "0.65", "TAPAS_AGENT_INTENT_CHECK": "0"}, home=str(tmp_path))
    svc = LLMServices(settings=s)
    assert svc.options is s.agent and (svc.options.tau, svc.options.intent_check) == (0.65, False)


def test_options_from_a_benchmarks_variables_and_explicit_options_win(tmp_path):
    env = {"TAPAS_HOME": str(tmp_path), "TAPAS_AGENT_MAX_ITERATIONS": "5"}
    assert LLMServices(env=env).options.max_iterations == 5
    mine = AgentSettings(max_iterations=2, max_tokens=256)
    assert LLMServices(env=env, options=mine).options is mine


def test_bad_options_are_refused_at_construction():
    with pytest.raises(ConfigError, match="max_tool_turns"):
        AgentSettings(max_tool_turns=0)
