"""A timeout explains itself: the configurations tried, the relaxed-reachability verdict, the grounded
size and a hint (planning.api._explain_timeout, planning.solver.no_plan_facts)."""

from __future__ import annotations

import asyncio

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.planning import api
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import no_plan_facts
from tapas_mcp.results import SolveResult

SETTINGS = load_settings(env={}, home="/tmp/unused-tapas-home")


class FakePool:
    """'solve' answers a timeout after a scripted delay; 'explain_no_plan' answers ``facts``."""

    def __init__(self, facts, solve_delay: float = 0.01):
        self.facts, self.delay, self.kinds = facts, solve_delay, []

    async def run_async(self, kind, payload, **kw):
        self.kinds.append(kind)
        if kind == "explain_no_plan":
            if isinstance(self.facts, Exception):
                raise self.facts
            return self.facts
        await asyncio.sleep(self.delay)
        return {"status": "timeout", "planner": payload["planner"], "message": "no plan within 5 s",
                "attempts": [{"planner": payload["planner"], "time_s": 5.0, "outcome": "timeout"}]}


def run(pool, **kw) -> SolveResult:
    return asyncio.run(api.solve_pddl(pool, SETTINGS, "(define (domain d))", "(define (problem p))", **kw))


def test_reachable_goals_say_the_budget_or_the_constraints():
    pool = FakePool({"unreachable": [], "ground_actions": 15266, "analysed": "original"})
    res = run(pool, planner="fast-downward", timeout_s=5)
    assert res.status == "timeout" and pool.kinds == ["solve", "explain_no_plan"]
    assert res.relaxed_reachable is True and res.ground_actions == 15266
    assert [(a.planner, a.outcome) for a in res.attempts] == [("fast-downward", "timeout")]
    assert "tried: fast-downward timeout after 5 s" in res.message and "15,266 ground actions" in res.message
    assert res.error.code == "timeout" and "raise timeout_s" in res.error.hint and "orientation" in res.error.hint
    assert res.error.details["unreachable_goals"] == []


def test_an_unreachable_goal_says_the_model_cannot_reach_it():
    pool = FakePool({"unreachable": ["painted(tile-1-1, white)"], "ground_actions": 40, "analysed": "original"})
    res = run(pool, planner="fast-downward", timeout_s=5)
    assert res.status == "timeout" and res.relaxed_reachable is False
    assert "so the model has no plan: painted(tile-1-1, white)" in res.message
    assert "cannot reach its goal" in res.error.hint and "painted(tile-1-1, white)" in res.error.hint
    assert res.error.details["unreachable_goals"] == ["painted(tile-1-1, white)"]


def test_a_failed_analysis_leaves_the_verdict_open_and_the_timeout_standing():
    res = run(FakePool(RuntimeError("no worker")), planner="fast-downward", timeout_s=5)
    assert res.status == "timeout" and res.relaxed_reachable is None and res.ground_actions is None
    assert "relaxed reachability not analysed" in res.message and "raise timeout_s" in res.error.hint


def test_the_race_lists_both_jobs():
    pool = FakePool({"unreachable": [], "ground_actions": 3, "analysed": "original"}, solve_delay=0.2)
    res = run(pool, timeout_s=30, stagger_s=0.05)
    assert [a.planner for a in res.attempts] == ["auto", api.PORTFOLIO_SECOND]
    assert res.model_dump(mode="json")  # the result is data


GRID = """(define (domain grid) (:requirements :strips :typing)
 (:types cell) (:predicates (at ?c - cell) (adj ?a ?b - cell) (painted ?c - cell))
 (:action move :parameters (?a ?b - cell) :precondition (and (at ?a) (adj ?a ?b))
  :effect (and (not (at ?a)) (at ?b)))
 (:action paint :parameters (?a ?b - cell) :precondition (and (at ?a) (adj ?a ?b))
  :effect (painted ?b)))"""
# adjacency read one way only: c3 can be left but never entered, so it cannot be painted
GRID_P = """(define (problem p) (:domain grid) (:objects c1 c2 c3 - cell)
 (:init (at c1) (adj c1 c2) (adj c2 c1) (adj c3 c2)) (:goal (and (painted c2) (painted c3))))"""

COUNTER = """(define (domain tower) (:requirements :typing :numeric-fluents)
 (:types pos) (:functions (height ?p - pos) (max-height))
 (:action up :parameters (?p - pos) :precondition (< (height ?p) (max-height)) :effect (increase (height ?p) 1))
 (:action down :parameters (?p - pos) :precondition (> (height ?p) 0) :effect (decrease (height ?p) 1)))"""
COUNTER_P = """(define (problem t) (:domain tower) (:objects a b - pos)
 (:init (= (height a) 0) (= (height b) 0) (= (max-height) 3)) (:goal (and (= (height a) 2) (= (height b) 3))))"""


def test_the_facts_name_unreachable_goals_in_the_original_names():
    facts = no_plan_facts(load_pddl(GRID, GRID_P).problem)
    assert facts["unreachable"] == ["painted(c3)"] and facts["analysed"] == "original"
    assert facts["ground_actions"] == 12  # 2 actions x 3 x 2 cells: the static adj narrows ?b to c1, c2


def test_a_bounded_numeric_problem_is_analysed_on_its_compilation():
    facts = no_plan_facts(load_pddl(COUNTER, COUNTER_P).problem)
    assert facts["analysed"] == "bounded-integer compilation" and facts["unreachable"] == []
    assert facts["ground_actions"] > 0


@pytest.mark.timeout(240)
def test_a_real_timeout_is_explained(tmp_path, llmp_dir):
    """termes p05 (ground truth, about 13 s with Fast Downward) in a 2 s budget."""
    from tapas_mcp.ops.runtime import Runtime

    settings = load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1)
    rt = Runtime.open(settings)
    try:
        d = (llmp_dir / "termes" / "domain.pddl").read_text()
        p = (llmp_dir / "termes" / "problems" / "p05.pddl").read_text()
        res = asyncio.run(api.solve_pddl(rt.pool, settings, d, p, timeout_s=2))
    finally:
        rt.close()
    assert res.status == "timeout", res.message
    assert res.attempts and res.attempts[0].planner == "fast-downward" and res.attempts[0].outcome == "timeout"
    assert res.relaxed_reachable is True and res.ground_actions > 1000
    assert "tried: fast-downward timeout" in res.message and "raise timeout_s" in res.error.hint
