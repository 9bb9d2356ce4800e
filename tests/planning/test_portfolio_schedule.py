"""The portfolio schedule is data (planning.portfolio.SCHEDULE): the race and the jobs read it."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from tapas_mcp.planning import api, portfolio, solver
from tapas_mcp.planning.pddl_io import load_pddl
from tests.planning.test_api_portfolio import SETTINGS, SOLVED, FakePool
from tests.planning.test_timeout_explained import COUNTER, COUNTER_P, GRID, GRID_P

UNBOUNDED = """(define (domain c) (:requirements :numeric-fluents) (:functions (count))
 (:action tick :parameters () :effect (increase (count) 1)))"""
UNBOUNDED_P = "(define (problem p) (:domain c) (:init (= (count) 0)) (:goal (>= (count) 3)))"


def _problem(d, p):
    return load_pddl(d, p).problem


def test_kinds_and_second_slots_follow_the_table():
    grid, counter, unbounded = _problem(GRID, GRID_P), _problem(COUNTER, COUNTER_P), _problem(UNBOUNDED, UNBOUNDED_P)
    assert [solver.schedule_kind(x) for x in (grid, counter, unbounded)] == ["classical", "numeric-compiled", "numeric"]
    assert solver.second_choice(grid, "fast-downward-hmax") == ("fast-downward-hmax", None, 1.0)
    planner, why, share = solver.second_choice(counter, "fast-downward-hmax")
    assert planner == "enhsp" and "ENHSP runs on the original" in why and share == 1.0
    planner, why, _ = solver.second_choice(unbounded, "fast-downward-hmax")
    assert planner is None and "no second configuration for a numeric problem" in why
    # the constants are the table's values
    assert api.PORTFOLIO_SECOND == portfolio.SCHEDULE["classical"][1].planner
    assert api.PORTFOLIO_STAGGER_S == portfolio.SCHEDULE["classical"][1].start_s == 3.0


def test_a_kind_without_a_second_slot_answers_the_second_job_at_once():
    out = solver.job_solve({"domain": UNBOUNDED, "problem": UNBOUNDED_P, "planner": "fast-downward-hmax",
                            "timeout_s": 30, "slot": "second"})
    assert out["status"] == "unsupported" and "no second configuration" in out["message"]


def test_the_second_job_gets_its_share_of_the_budget(monkeypatch):
    seen = []
    monkeypatch.setattr(solver, "solve_problem", lambda problem, planner, timeout, **kw: seen.append((planner, timeout))
                        or solver.SolveResult(status="timeout", planner=planner))
    hmax = dataclasses.replace(portfolio.SCHEDULE["classical"][1], planner="fast-downward-opt", share=0.5)
    monkeypatch.setitem(portfolio.SCHEDULE, "classical", (portfolio.SCHEDULE["classical"][0], hmax))
    solver.job_solve({"domain": GRID, "problem": GRID_P, "planner": "fast-downward-hmax", "timeout_s": 20,
                      "slot": "second"})
    assert seen == [("fast-downward-opt", 10.0)]


def test_the_race_starts_the_second_slot_when_the_table_says(monkeypatch):
    for kind, slots in list(portfolio.SCHEDULE.items()):
        if len(slots) > 1:
            monkeypatch.setitem(portfolio.SCHEDULE, kind, (slots[0], dataclasses.replace(slots[1], start_s=0.05)))
    pool = FakePool({"auto": (5.0, SOLVED), api.PORTFOLIO_SECOND: (0.01, SOLVED)})
    res = asyncio.run(api.solve_pddl(pool, SETTINGS, "(define (domain d))", "(define (problem p))", timeout_s=30))
    assert pool.calls == ["auto", api.PORTFOLIO_SECOND] and res.total_time_s < 2.0
    assert pool.payloads[1]["timeout_s"] == pytest.approx(30 - 0.05)
