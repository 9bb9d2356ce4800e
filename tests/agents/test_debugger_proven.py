"""The solver-debugger's facts tell a proof of unsolvability from a planner that gave up (issue 23)."""

from __future__ import annotations

from tapas_mcp.agents.debugger import Failure
from tapas_mcp.results import SolveResult


def _facts(proven: bool, unreachable: list[str]) -> list[str]:
    res = SolveResult(status="unsolvable", proven=proven, planner="tamer", message="no plan")
    return Failure.from_solve(res, unreachable=unreachable).facts


def test_a_search_that_gave_up_is_said_to_be_no_proof():
    facts = _facts(False, [])
    assert any(f.startswith("not proven unsolvable: tamer gave up") for f in facts), facts
    assert not any(f.startswith("not proven") for f in _facts(True, []))
    # goals unreachable even ignoring deletes prove it by themselves: no "not proven" fact then
    assert not any(f.startswith("not proven") for f in _facts(False, ["on(a, b)"]))
