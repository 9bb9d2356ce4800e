"""The staggered planner portfolio of planning.api.solve_pddl, with a fake pool (timing is scripted)."""

from __future__ import annotations

import asyncio

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import InvalidInput, PDDLError
from tapas_mcp.planning import api


class FakePool:
    """run_async('solve') answers after a scripted delay per planner; records calls and cancellations."""

    def __init__(self, script: dict[str, tuple[float, dict]]):
        self.script = script
        self.calls: list[str] = []
        self.payloads: list[dict] = []
        self.cancelled: list[str] = []

    async def run_async(self, kind, payload, **kw):
        planner = payload["planner"]
        self.calls.append(planner)
        self.payloads.append(payload)
        delay, result = self.script[planner]
        try:
            await asyncio.sleep(delay)
        except asyncio.CancelledError:
            self.cancelled.append(planner)
            raise
        return {"planner": planner, **result}


SOLVED = {"status": "solved", "plan": [], "length": 0}
SETTINGS = load_settings(env={}, home="/tmp/unused-tapas-home")


def run(pool, **kw):
    return asyncio.run(api.solve_pddl(pool, SETTINGS, "(define (domain d))", "(define (problem p))", **kw))


def test_fast_first_choice_runs_alone():
    pool = FakePool({"auto": (0.01, SOLVED)})
    res = run(pool, stagger_s=0.2)
    assert res.status == "solved" and pool.calls == ["auto"]


def test_slow_first_choice_is_raced_and_the_loser_killed():
    pool = FakePool({"auto": (5.0, SOLVED), api.PORTFOLIO_SECOND: (0.05, SOLVED)})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.planner == api.PORTFOLIO_SECOND
    assert "raced" in res.planner_reason
    assert pool.calls == ["auto", api.PORTFOLIO_SECOND]
    assert pool.cancelled == ["auto"]
    assert res.total_time_s < 2.0


def test_first_choice_wins_when_it_finishes_first_after_the_stagger():
    pool = FakePool({"auto": (0.3, SOLVED), api.PORTFOLIO_SECOND: (5.0, SOLVED)})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.planner == "auto" and "won a staggered race" in res.planner_reason
    assert pool.cancelled == [api.PORTFOLIO_SECOND]


def test_proven_unsolvable_from_first_choice_is_decisive_but_a_failing_second_is_not():
    pool = FakePool({"auto": (0.3, {"status": "unsolvable", "proven": True}), api.PORTFOLIO_SECOND: (5.0, SOLVED)})
    assert run(pool, stagger_s=0.1, timeout_s=30).status == "unsolvable"
    pool = FakePool({"auto": (0.4, SOLVED), api.PORTFOLIO_SECOND: (0.05, {"status": "unsupported"})})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.status == "solved" and res.planner == "auto"


@pytest.mark.parametrize("first_delay", [0.01, 0.3])  # before the stagger, and during the race
def test_an_unsolvable_that_is_no_proof_lets_the_second_job_find_the_plan(first_delay):
    gave_up = {"status": "unsolvable", "proven": False, "message": "no plan found, not proven unsolvable"}
    pool = FakePool({"auto": (first_delay, gave_up), api.PORTFOLIO_SECOND: (0.4, SOLVED)})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.status == "solved" and res.planner == api.PORTFOLIO_SECOND, res
    assert pool.calls == ["auto", api.PORTFOLIO_SECOND]


def test_a_proof_from_the_second_job_outranks_a_first_choice_that_gave_up():
    pool = FakePool({"auto": (0.3, {"status": "unsolvable", "proven": False}),
                     api.PORTFOLIO_SECOND: (0.2, {"status": "unsolvable", "proven": True, "planner": "hmax"})})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.status == "unsolvable" and res.proven and res.planner == "hmax"


def test_both_failing_reports_the_first_choice_and_mentions_the_second():
    pool = FakePool({"auto": (0.3, {"status": "timeout"}), api.PORTFOLIO_SECOND: (0.2, {"status": "error",
                                                                                         "message": "boom"})})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert res.status == "timeout" and api.PORTFOLIO_SECOND in res.message and "boom" in res.message


def test_explicit_planner_never_races():
    pool = FakePool({"enhsp": (0.3, SOLVED)})
    assert run(pool, planner="enhsp", stagger_s=0.1).planner == "enhsp"
    assert pool.calls == ["enhsp"]


def test_job_errors_map_to_feedback_errors():
    pool = FakePool({"auto": (0.0, {"error": {"code": "pddl_error", "message": "line 1: unbalanced"}})})
    with pytest.raises(PDDLError):
        run(pool)
    pool = FakePool({"bogus": (0.0, {"error": {"code": "invalid_input", "message": "unknown planner"}})})
    with pytest.raises(InvalidInput):
        run(pool, planner="bogus")


def test_the_second_job_is_marked_so_the_job_picks_its_planner_by_the_problem_kind():
    # a numeric problem whose first job runs Fast Downward on the compilation: the second job
    # (the job decides: solver.second_choice) is ENHSP on the original, and its win says so
    enhsp = {**SOLVED, "planner": "enhsp", "planner_reason": "second configuration: ENHSP on the original problem"}
    pool = FakePool({"auto": (5.0, SOLVED), api.PORTFOLIO_SECOND: (0.05, enhsp)})
    res = run(pool, stagger_s=0.1, timeout_s=30)
    assert [p.get("slot") for p in pool.payloads] == [None, "second"]
    assert pool.payloads[1]["timeout_s"] == pytest.approx(30 - 0.1)  # one budget
    assert res.planner == "enhsp" and "raced" in res.planner_reason and "ENHSP on the original" in res.planner_reason
