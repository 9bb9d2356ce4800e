"""The rag index's word splitter goes through tapas_mcp.vocab.tokens (issue 23): the same tokens as the
splitter it replaced, over the whole shipped corpus and the identifiers that had their own rule."""

from __future__ import annotations

import re

import pytest

from tapas_mcp.rag.corpus import corpus
from tapas_mcp.rag.index import _STOP, tokenize


def _old_tokenize(text: str) -> list[str]:  # the splitter before issue 23, kept as the oracle
    out: list[str] = []
    for raw in re.findall(r"[A-Za-z_][A-Za-z0-9_]*|\d+", text):
        low = raw.lower()
        if low not in _STOP and len(low) > 1:
            out.append(low)
        parts = [p for p in re.split(r"_|(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", raw) if p]
        if len(parts) > 1:
            out.extend(p.lower() for p in parts if len(p) > 1 and p.lower() not in _STOP)
    return out


@pytest.mark.parametrize("text,expected", [
    ("UPTypeError", ["uptypeerror", "up", "type", "error"]),
    ("add_fluent", ["add_fluent", "add", "fluent"]),
    ("PDDLReader x2Y __init__", ["pddlreader", "pddl", "reader", "x2y", "x2", "__init__"]),
    ("the OneshotPlanner", ["oneshotplanner", "oneshot", "planner"]),
])
def test_identifiers_split_as_before(text, expected):
    assert tokenize(text) == expected == _old_tokenize(text)


def test_the_whole_corpus_tokenizes_as_before():
    passages = corpus()
    assert len(passages) > 50
    for p in passages:
        assert tokenize(p.text) == _old_tokenize(p.text), p.id
