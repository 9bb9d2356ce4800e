"""bench execution (issue 15): the rows per task and mode, and the stand-in LLM that counts calls
and decides nothing (it gives a step up, it judges no goal)."""

from __future__ import annotations

import anyio

from tapas_mcp.bench import execution
from tapas_mcp.llm import LLMRequest, Message


def test_stand_in_decides_nothing():
    llm = execution.stand_in_backend()
    ex = anyio.run(llm.acomplete, LLMRequest(messages=[Message.user("step")], metadata={"agent": "executor"}))
    assert [c.name for c in ex.tool_calls] == ["step_failed"]
    va = anyio.run(llm.acomplete, LLMRequest(messages=[Message.user("goal")], metadata={"agent": "validator"}))
    assert '"unverified": {}' in va.text and llm.calls == 2


def test_kitchen_rows_side_by_side(tmp_path):
    section = anyio.run(lambda: execution.bench_execution(1, tasks=("kitchen task",), home=str(tmp_path / "h")))
    rows = {r["mode"]: r for r in section["rows"]}
    assert set(rows) == {"llm", "deterministic"} and section["llm"] in ("stand-in", "configured")
    for r in rows.values():
        assert r["status"] == ["success"] and r["steps"] >= 18 and r["s_per_step"] > 0
        assert r["llm_calls_per_step"] <= 0.3 and r["grounded_by"] == {"deterministic": r["steps"]}
    assert "the microwave was left on" in rows["llm"]["side_effects"]
    text = "\n".join(execution.lines(section))
    assert "LLM calls/step" in text and "kitchen task   llm" in text and "kitchen task   deterministic" in text
