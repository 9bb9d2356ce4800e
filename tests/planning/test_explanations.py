"""Issue 13's rough edges in the planning layer: UP parser messages become clear codes and hints,
an unsolvable problem names its unreachable goals, a goal that already holds is said, a problem
written for another domain gets a note. Run in-process (the jobs are plain functions)."""

from __future__ import annotations

import pytest

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.analysis import goals_hold_initially, unsolvable_hint
from tapas_mcp.planning.jobs import JOBS
from tapas_mcp.planning.pddl.normalize import normalize_pddl
from tapas_mcp.planning.pddl_io import parse_pddl

from test_pddl_io import BW_DOMAIN, BW_PROBLEM

# the logistics-like example of the issue: (in-cty ?loc-from ?city) with an undeclared predicate
LOG_DOMAIN = """(define (domain logistics) (:requirements :strips :typing)
 (:types truck location city package)
 (:predicates (at ?o - package ?l - location) (truck-at ?t - truck ?l - location) (in ?p - package ?t - truck))
 (:action drive :parameters (?t - truck ?loc-from - location ?loc-to - location ?city - city)
   :precondition (and (truck-at ?t ?loc-from) (in-cty ?loc-from ?city))
   :effect (and (truck-at ?t ?loc-to) (not (truck-at ?t ?loc-from)))))"""


def _err(domain: str, problem: str | None = None) -> PDDLError:
    with pytest.raises(PDDLError) as ei:
        parse_pddl(domain, problem)
    return ei.value


@pytest.mark.parametrize("domain, problem, code, words, hint_words", [
    (LOG_DOMAIN, None, "pddl_undeclared_name", ["domain PDDL (line 5", "'in-cty'", "not a declared predicate"],
     ["(:predicates", "truck-at"]),
    (BW_DOMAIN, BW_PROBLEM.replace("(on b c)", "(on b pkg9)"), "pddl_undeclared_name",
     ["problem PDDL (line 4", "'pkg9' is not a declared object"], ["(:objects pkg9", "a, b, c"]),
    (BW_DOMAIN.replace("(holding ?x) (clear ?y)", "(holding ?x) (clear ?z)"), None, "pddl_undeclared_name",
     ["?z", "action stack", ":parameters"], ["?z - <type>", "?x, ?y"]),
    (BW_DOMAIN.replace("(:types block)", "(:types block place)"),
     BW_PROBLEM.replace("a b c - block", "a b c - block t - place").replace("(on b c)", "(on b t)"),
     "pddl_type_error", ["on(b, t)", "wrong type", "t - place"], ["(on ?x - block ?y - block)"]),
    (BW_DOMAIN, BW_PROBLEM.replace("(on b c)", "(on b)"), "pddl_arity_error", ["on takes 2 argument(s)", "gives it 1"],
     ["(on ?x - block ?y - block)"]),
    (BW_DOMAIN, BW_PROBLEM.replace("- block)", "- blok)"), "pddl_error", ["'blok'"], ["did you mean 'block'"]),
])
def test_up_parser_messages_get_codes_and_hints(domain, problem, code, words, hint_words):
    e = _err(domain, problem)
    assert e.code == code, e.message
    for w in words:
        assert w in e.message, e.message
    assert e.hint, e.message
    for w in hint_words:
        assert w in e.hint, e.hint
    assert "SyntaxError" not in str(e.details) and "hint" not in e.message


def test_the_parse_job_returns_the_same_codes():
    r = JOBS["parse_pddl"]({"domain": LOG_DOMAIN})
    assert r["error"]["code"] == "pddl_undeclared_name" and r["error"]["hint"]
    assert r["error"]["details"]["name"] == "in-cty" and r["error"]["details"]["file"] == "domain"


def test_a_problem_for_another_domain_gets_a_note():
    norm = normalize_pddl(BW_DOMAIN, BW_PROBLEM.replace("(:domain bw)", "(:domain other)"))
    assert any("'other'" in n and "'bw'" in n for n in norm.notes), norm.notes
    assert not any("domain" in n for n in normalize_pddl(BW_DOMAIN, BW_PROBLEM).notes)
    r = JOBS["parse_pddl"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM.replace("(:domain bw)", "(:domain other)")})
    assert any("'other'" in n for n in r["notes"])
    s = JOBS["solve"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM.replace("(:domain bw)", "(:domain other)"),
                       "timeout_s": 30})
    assert s["status"] == "solved" and "'other'" in s["message"]


def test_unsolvable_names_the_unreachable_goals():
    # nothing can make (on a b) true: pickup needs (handempty), which the initial state lacks
    prob = BW_PROBLEM.replace(" (handempty))", ")")
    r = JOBS["solve"]({"domain": BW_DOMAIN, "problem": prob, "timeout_s": 30})
    assert r["status"] == "unsolvable"
    err = r["error"]
    assert err["code"] == "unsolvable" and sorted(err["details"]["unreachable_goals"]) == ["on(a, b)", "on(b, c)"]
    assert "on(a, b)" in err["hint"] and "initial state" in err["hint"] and "on(a, b)" in r["message"]
    # reachable in the relaxation but conflicting goals: the hint says so
    prob2 = BW_PROBLEM.replace("(:goal (and (on a b) (on b c)))", "(:goal (and (on a b) (on b a)))")
    r2 = JOBS["solve"]({"domain": BW_DOMAIN, "problem": prob2, "timeout_s": 30})
    assert r2["status"] == "unsolvable" and r2["error"]["details"]["unreachable_goals"] == []
    assert "conflict" in r2["error"]["hint"]
    assert "numeric or temporal" in unsolvable_hint(None)


def test_a_goal_that_already_holds_is_said():
    prob = BW_PROBLEM.replace("(:goal (and (on a b) (on b c)))", "(:goal (and (ontable a) (clear b)))")
    assert goals_hold_initially(parse_pddl(BW_DOMAIN, prob)) is True
    assert goals_hold_initially(parse_pddl(BW_DOMAIN, BW_PROBLEM)) is False
    r = JOBS["solve"]({"domain": BW_DOMAIN, "problem": prob, "timeout_s": 30})
    assert r["status"] == "solved" and r["plan"] == [] and "already holds in the initial state" in r["message"]
    p = JOBS["parse_pddl"]({"domain": BW_DOMAIN, "problem": prob})
    assert any("already holds" in n for n in p["notes"])
    assert not any("already holds" in n for n in JOBS["parse_pddl"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM})["notes"])
