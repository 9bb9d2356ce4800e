"""RAG corpus and retrieval: built from the installed UP, cookbook ids, hit rate >= 0.8, rebuilds."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import importlib

corpus_mod = importlib.import_module("tapas_mcp.rag.corpus")
from tapas_mcp.rag.corpus import api_passages, cookbook_passages, corpus_fingerprint
from tapas_mcp.rag.index import SHIPPED_VECTORS, _vkey, build_index, embed_text, load_vectors, tokenize

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "bench"))
import retrieval as bench  # noqa: E402


def test_api_corpus_comes_from_the_installed_package():
    import inspect

    from unified_planning.model import Problem

    passages = {p.id: p for p in api_passages()}
    p = passages["api:unified_planning.model.problem.Problem.add_fluent"]
    assert "default_initial_value" in p.text  # the signature
    first_line = inspect.getdoc(Problem.add_fluent).splitlines()[0]
    assert first_line in p.text  # the docstring, read at run time
    for needed in ("api:unified_planning.shortcuts.OneshotPlanner", "api:unified_planning.io.pddl_writer.PDDLWriter",
                   "api:unified_planning.model.action.InstantaneousAction", "api:unified_planning.exceptions.UPTypeError"):
        assert needed in passages, needed
    assert all(p.source == "api" for p in passages.values())


def test_cookbook_sections_have_unique_ids_and_fixes():
    cb = cookbook_passages()
    assert len(cb) >= 30 and len({p.id for p in cb}) == len(cb)
    assert all(p.id.startswith("cookbook:") and len(p.text) > 150 for p in cb)


def test_labelled_cases_point_at_existing_passages():
    cases = bench.load_cases()
    ids = {p.id for p in cookbook_passages()} | {p.id for p in api_passages()}
    assert len(cases) >= 30 and len({c["id"] for c in cases}) == len(cases)
    assert [c["expected"] for c in cases if c["expected"] not in ids] == []


def test_top3_hit_rate_at_least_0_8(retriever):
    res = bench.rag_hit_rate(retriever, bench.load_cases(), k=3)
    assert res["top3"] >= 0.8, json.dumps(res["misses"], indent=1)


def test_search_reports_ranks_and_filters_by_source(retriever):
    hits = retriever.search("how do I export the domain to PDDL text", k=5)
    assert hits and all(h.score > 0 for h in hits)
    assert any(h.id in ("cookbook:pddl-writer-export", "api:unified_planning.io.pddl_writer.PDDLWriter.get_domain") for h in hits)
    api_only = retriever.search("add a fluent to the problem with a default value", k=3, source="api")
    assert api_only and all(h.source == "api" for h in api_only)
    assert retriever.search("   ") == []


def test_shipped_vectors_match_the_model():
    cache = load_vectors(SHIPPED_VECTORS)
    from tapas_mcp.memory.embeddings import MiniLMEmbeddingFunction

    sample = cookbook_passages()[:4]
    fresh = MiniLMEmbeddingFunction().encode([embed_text(p) for p in sample])
    for p, v in zip(sample, fresh):
        key = _vkey(embed_text(p))
        assert key in cache, f"resources/corpus/vectors.npz is stale for {p.id}: run write_shipped_vectors()"
        assert float(np.dot(cache[key], v)) > 0.999


def test_rebuilt_when_corpus_changes_and_progress_reported(tmp_path, monkeypatch):
    small = cookbook_passages()[:5]
    seen: list[tuple[float, str]] = []
    r1 = build_index(lambda f, m: seen.append((f, m)), path=tmp_path, passages=small)
    assert len(r1) == 5 and seen[0][0] == 0.0 and seen[-1][0] == 1.0
    seen.clear()
    again = build_index(lambda f, m: seen.append((f, m)), path=tmp_path, passages=small)
    assert again is not r1 and again.fingerprint == r1.fingerprint  # no module cache: the caller keeps it
    assert seen == [(1.0, "index up to date (5 passages)")]  # reopened, nothing embedded again
    again.close()
    # a new UP version changes the fingerprint -> a new collection replaces the old one
    monkeypatch.setattr(corpus_mod, "up_version", lambda: "9.9.9")
    assert corpus_fingerprint(small) != r1.fingerprint
    import tapas_mcp.rag.index as index_mod

    monkeypatch.setattr(index_mod, "up_version", lambda: "9.9.9")
    r2 = build_index(path=tmp_path, passages=small[:3])
    assert r2 is not r1 and len(r2) == 3
    from tapas_mcp.memory.chroma import open_client

    client = open_client(path=tmp_path)
    names = [c if isinstance(c, str) else c.name for c in client.list_collections()]
    client.close()
    assert names == ["up_docs_" + r2.fingerprint]


def test_tokenize_splits_identifiers():
    toks = tokenize("UPTypeError in add_effect(FluentExp)")
    assert {"uptypeerror", "type", "error", "add_effect", "add", "effect", "fluentexp", "fluent", "exp"} <= set(toks)
