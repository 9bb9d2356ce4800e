"""Fixtures for the agent tests: a real Runtime (store + sandbox) and scripted LLM agents.

The scripted replies stand in for an LLM: they test the agents' *behaviour* (loops, tool calls,
commits, questions), never model capability.
"""

from __future__ import annotations

import dataclasses
import shutil

import pytest

from tapas_mcp.config import AgentSettings, load_settings
from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.ops.runtime import LLMServices, Runtime
from tapas_mcp.agents import prompts


class Agents:
    """One ScriptedBackend per agent: ``Agents(domain_generator=[...], critic=[...])``."""

    def __init__(self, **scripts) -> None:
        self.backends = {name: ScriptedBackend(replies, model=f"scripted-{name}") for name, replies in scripts.items()}

    def __call__(self, agent: str) -> ScriptedBackend:
        if agent not in self.backends:
            self.backends[agent] = ScriptedBackend([], model=f"scripted-{agent}")
        return self.backends[agent]

    def add(self, agent: str, *replies) -> None:
        self(agent).add(*replies)

    def calls(self, agent: str) -> int:
        return self(agent).calls

    def total_calls(self) -> int:
        """LLM calls made by all the agents (what a result's ``llm_usage.calls`` must count)."""
        return sum(b.calls for b in self.backends.values())

    def remaining(self) -> dict[str, int]:
        return {k: b.remaining for k, b in self.backends.items() if b.remaining}


def ok(score: float = 0.9, feedback: str = "ok") -> str:
    """A critic reply."""
    return '{"score": %s, "feedback": "%s"}' % (score, feedback)


def py(code: str, text: str = "Here is the code.") -> str:
    return f"{text}\n```python\n{code}\n```\n"


@pytest.fixture()
def edit_prompt(tmp_path, monkeypatch):
    """``edit_prompt(name, text)``: the agents read ``resources/prompts`` from a copy in which
    ``<name>.md`` says ``text`` (to show that a message comes from its prompt file)."""
    copy = tmp_path / "prompts"
    shutil.copytree(prompts.PROMPT_DIR, copy)
    monkeypatch.setattr(prompts, "PROMPT_DIR", copy)
    return lambda name, text: (copy / f"{name}.md").write_text(text, encoding="utf-8")


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="session")
def settings(tmp_path_factory):
    return load_settings(env={}, home=str(tmp_path_factory.mktemp("agents") / "home"), sandbox_workers=1)


@pytest.fixture(scope="session")
def rt(settings):
    """One runtime for the module's tests (warm sandbox); every test works in new workspaces."""
    runtime = Runtime.open(settings)
    try:
        yield runtime
    finally:
        runtime.close()


@pytest.fixture()
def attach(rt):
    """``attach(agents, **options)`` -> a Runtime on the shared store and sandbox whose LLM services
    are the scripted agents (injected through the constructor)."""

    def _attach(agents: Agents | None, **options) -> Runtime:
        llm = LLMServices(agents, options=AgentSettings(**options), env={})
        return dataclasses.replace(rt, llm=llm, memory=None)

    return _attach
