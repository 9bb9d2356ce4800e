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


class _Closing:
    def __init__(self) -> None:
        self.closed = 0

    def close(self) -> None:
        self.closed += 1


def _runtime(home):
    from tapas_mcp.ops.runtime import Runtime

    s = load_settings(env={}, home=str(home))
    return Runtime(settings=s, store=_Closing(), pool=_Closing(), llm=LLMServices(lambda a: None, settings=s))


def test_two_runtimes_share_no_chroma_client_and_close_closes(tmp_path):
    """The memory store's client and embedding function belong to the runtime, not to a module cache."""
    a, b = _runtime(tmp_path / "a"), _runtime(tmp_path / "b")
    try:
        ma, mb = a.memory_store(), b.memory_store()
        assert a.memory_store() is ma  # opened once per runtime
        assert ma._client is a.chroma.client(path=tmp_path / "a" / "chroma")
        assert ma._client is not mb._client and ma._ef is not mb._ef
        ma.store("for problems involving the fridge, close the fridge afterwards")
        assert ma.count() == 1 and mb.count() == 0
        client = ma._client
    finally:
        a.close()
    assert a.chroma.closed and client._closed  # chromadb's own flag: the client was closed
    assert a.store.closed == 1 and a.pool.closed == 1
    with pytest.raises(ConfigError, match="closed"):
        a.chroma.client(path=tmp_path / "a" / "chroma")
    assert not b.chroma.closed and mb.count() == 0  # the other runtime is untouched
    b.close()


def test_the_retriever_shares_the_runtimes_embedding_function_and_closes_with_it(tmp_path, monkeypatch):
    import tapas_mcp.rag.index as index_mod
    from tapas_mcp.rag.corpus import cookbook_passages

    small = cookbook_passages()[:3]
    real = index_mod.build_index
    monkeypatch.setattr(index_mod, "build_index", lambda cb, **kw: real(cb, passages=small, **kw))
    rt = _runtime(tmp_path)
    r = rt.doc_retriever()
    assert rt.doc_retriever() is r and r.ef is rt.memory_store()._ef  # one model load per runtime
    assert r.search("PDDLWriter", k=1)
    rt.close()
    assert rt.chroma.closed
