"""ops.memory_ops: store / recall / forget / listing over the runtime's one memory store (no MCP)."""

from __future__ import annotations

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.ops import memory_ops
from tapas_mcp.ops.runtime import Runtime

FRIDGE = "for problems involving the fridge, append a goal to close the fridge"


@pytest.fixture()
def rt(tmp_path):
    return Runtime(settings=load_settings(env={}, home=str(tmp_path / "home")), store=None, pool=None)


def test_store_recall_forget_round_trip(rt):
    stored = memory_ops.store(rt, FRIDGE, "(not (is_open fridge))", "goal_generator")
    assert (stored.count, stored.mode, stored.entry.id) == (1, "embedded", stored.id)
    assert stored.entry.scope == "goal_generator" and stored.entry.details == "(not (is_open fridge))"
    assert rt.memory_store() is rt.memory_store()  # one store per runtime

    hit = memory_ops.recall(rt, "Put the salmon in the fridge and heat the pie", k=3)
    assert hit.retrieved == 1 and hit.memories[0].entry.id == stored.id and hit.memories[0].score > hit.threshold
    miss = memory_ops.recall(rt, "stack block a on block b")
    assert miss.retrieved == 0 and miss.memories and miss.memories[0].above_threshold is False  # shown, below
    assert memory_ops.recall(rt, FRIDGE, scope="domain_generator").memories == []  # scoped to another agent

    listed = memory_ops.listing(rt)
    assert (listed["count"], listed["mode"], [m["id"] for m in listed["memories"]]) == (1, "embedded", [stored.id])
    assert listed["threshold"] == hit.threshold

    gone = memory_ops.forget(rt, stored.id)
    assert gone.forgotten.summary == FRIDGE and gone.count == 0 and memory_ops.listing(rt)["memories"] == []


def test_bad_input_is_a_structured_error_and_changes_nothing(rt):
    memory_ops.store(rt, FRIDGE)
    with pytest.raises(InvalidInput):
        memory_ops.store(rt, "   ")
    with pytest.raises(NotFound):
        memory_ops.forget(rt, "no-such-memory")
    assert memory_ops.listing(rt)["count"] == 1
