"""PDDL hygiene, normalisation and parsing (tapas_mcp.planning.pddl_io, pddl.normalize)."""

from __future__ import annotations

import time

import pytest

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl.normalize import normalize_pddl
from tapas_mcp.planning.pddl.sexpr import MAX_DEPTH
from tapas_mcp.planning.pddl_io import load_pddl, parse_pddl, write_pddl

BW_DOMAIN = """(define (domain bw)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (holding ?x - block) (handempty))
  (:action pickup :parameters (?x - block)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action putdown :parameters (?x - block)
    :precondition (holding ?x)
    :effect (and (not (holding ?x)) (clear ?x) (handempty) (ontable ?x)))
  (:action stack :parameters (?x - block ?y - block)
    :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y)))
  (:action unstack :parameters (?x - block ?y - block)
    :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (clear ?y) (not (clear ?x)) (not (handempty)) (not (on ?x ?y)))))
"""
BW_PROBLEM = """(define (problem p) (:domain bw)
  (:objects a b c - block)
  (:init (clear a) (clear b) (clear c) (ontable a) (ontable b) (ontable c) (handempty))
  (:goal (and (on a b) (on b c))))
"""


def _err(domain, problem=None, **kw) -> PDDLError:
    with pytest.raises(PDDLError) as ei:
        parse_pddl(domain, problem, **kw)
    return ei.value


# ------------------------------------------------------------------------------------- basics
def test_parse_plain_blocksworld():
    p = parse_pddl(BW_DOMAIN, BW_PROBLEM)
    assert {a.name for a in p.actions} == {"pickup", "putdown", "stack", "unstack"}
    assert len(p.all_objects) == 3
    assert normalize_pddl(BW_DOMAIN, BW_PROBLEM).notes == []


def test_domain_only_and_case_insensitive():
    p = parse_pddl(BW_DOMAIN.replace("pickup", "PickUp"))
    assert p.has_action("pickup")


def test_write_pddl_roundtrip():
    p = parse_pddl(BW_DOMAIN, BW_PROBLEM)
    d, q = write_pddl(p)
    assert "(:action stack" in d and "(:objects" in q
    p2 = parse_pddl(d, q)
    assert {a.name for a in p2.actions} == {a.name for a in p.actions}


# --------------------------------------------------------------------------------- hostile input
def test_truncated():
    e = _err(BW_DOMAIN[: len(BW_DOMAIN) // 2])
    assert "never closed" in e.message and "truncated" in e.message
    assert e.details["line"] >= 1


def test_unbalanced_extra_paren():
    e = _err(BW_DOMAIN.replace("(handempty))\n  (:action pickup", "(handempty)))\n  (:action pickup"))
    assert "closes nothing" in e.message or "more than one top-level" in e.message or "outside" in e.message
    assert "line" in e.details


def test_deep_nesting_is_refused_fast():
    deep = "(and " * 60 + "(clear ?x)" + ")" * 60
    dom = BW_DOMAIN.replace("(holding ?x)\n", deep + "\n", 1)
    t = time.monotonic()
    e = _err(dom)
    assert f"more than {MAX_DEPTH}" in e.message and e.details["line"] == 9
    assert time.monotonic() - t < 1


@pytest.mark.parametrize("what", ["predicates", "actions"])
def test_too_many_declarations_refused(what):
    from tapas_mcp.planning.pddl.normalize import MAX_DECLARATIONS

    n = MAX_DECLARATIONS + 1
    if what == "predicates":
        dom = BW_DOMAIN.replace("(handempty))\n", "(handempty) " + " ".join(f"(q{i})" for i in range(n)) + ")\n", 1)
    else:
        extra = "".join(f"(:action a{i} :parameters () :precondition (handempty) :effect (not (handempty)))\n"
                        for i in range(n))
        dom = BW_DOMAIN.rstrip().removesuffix(")") + extra + ")"
    e = _err(dom, BW_PROBLEM)
    assert f"too many {what}" in e.message and e.details["limit"] == MAX_DECLARATIONS
    # at the limit it is still accepted by our own checks (UP may be slow, but that is its business)
    assert normalize_pddl(BW_DOMAIN, BW_PROBLEM).domain


def test_many_objects_refused_fast():
    objs = " ".join(f"o{i}" for i in range(50_000))
    prob = BW_PROBLEM.replace("a b c - block", objs + " a b c - block")
    t = time.monotonic()
    e = _err(BW_DOMAIN, prob)
    assert "too many objects" in e.message and "50003" in e.message
    assert time.monotonic() - t < 3


def test_size_cap():
    e = _err(BW_DOMAIN, BW_PROBLEM, max_bytes=200)
    assert "limit of 200" in e.message


def test_nul_bytes():
    assert "NUL" in _err(BW_DOMAIN.replace("(:types", "(:ty\x00pes")).message
    assert "NUL" in _err(BW_DOMAIN.encode().replace(b"(:types", b"(:ty\x00pes")).message


def test_invalid_utf8():
    e = _err(BW_DOMAIN.encode().replace(b"block)", b"bl\xffock)", 1))
    assert "UTF-8" in e.message and e.details["line"] == 3


def test_bom_accepted():
    assert parse_pddl("\ufeff" + BW_DOMAIN, BW_PROBLEM).has_action("stack")
    assert parse_pddl(b"\xef\xbb\xbf" + BW_DOMAIN.encode(), BW_PROBLEM.encode()).has_action("stack")


def test_unknown_requirement():
    e = _err(BW_DOMAIN.replace(":typing", ":typing :quantum-entanglement"))
    assert ":quantum-entanglement" in e.message and e.hint and ":strips" in e.hint


def test_path_like_names_are_harmless(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    e = _err(BW_DOMAIN, BW_PROBLEM.replace("a b c - block", "../../etc/passwd b c - block"))
    assert "invalid" in e.message and "../../etc/passwd" in e.message
    e = _err(BW_DOMAIN.replace("(domain bw)", "(domain /etc/passwd)"))
    assert e.code == "pddl_error"
    assert list(tmp_path.iterdir()) == []


def test_wrong_file_kind_and_garbage():
    assert "expected (define (domain" in _err(BW_PROBLEM).message
    assert "empty" in _err("   ").message
    assert "outside" in _err("hello (define)").message
    assert "no (:goal" in _err(BW_DOMAIN, BW_PROBLEM.replace("(:goal (and (on a b) (on b c)))", "")).message


def test_undeclared_type_and_up_errors_are_pddl_errors():
    e = _err(BW_DOMAIN, BW_PROBLEM.replace("- block)", "- brick)"))
    assert "brick" in e.message and e.details["file"] == "problem"
    e = _err(BW_DOMAIN, BW_PROBLEM.replace("(handempty))", "(handempty) (flying a))"))
    assert e.code == "pddl_undeclared_name" and isinstance(e, PDDLError) and e.details["name"] == "flying"


# ----------------------------------------------------------------------------------- normalising
EITHER_DOMAIN = """(define (domain store)
  (:requirements :typing)
  (:types hoist surface place area - object  container depot - place  storearea transitarea - area
          area crate - surface)
  (:predicates (in ?x - (either storearea crate) ?p - place) (at ?h - hoist ?a - area)
               (holding ?h - hoist ?x - (either crate storearea)))
  (:action grab :parameters (?h - hoist ?x - (either crate transitarea) ?p - place)
    :precondition (and (in ?x ?p))
    :effect (and (not (in ?x ?p)) (holding ?h ?x))))
"""
EITHER_PROBLEM = """(define (problem s1) (:domain store)
  (:objects h - hoist c1 - crate s1 - storearea t1 - transitarea d - depot)
  (:init (in c1 d) (in s1 d))
  (:goal (holding h c1)))
"""


def test_either_in_predicates_becomes_common_supertype():
    r = load_pddl(EITHER_DOMAIN, EITHER_PROBLEM)
    p = r.problem
    in_ = p.fluent("in")
    assert in_.signature[0].type.name == "surface"
    assert any("closest common supertype" in n for n in r.normalized.notes)
    assert any("declared twice" in n for n in r.normalized.notes)  # 'area' under object and under surface


def test_either_in_action_parameters_is_expanded_and_mapped_back():
    from tapas_mcp.planning.solver import solve_problem

    r = load_pddl(EITHER_DOMAIN, EITHER_PROBLEM)
    names = r.names
    assert sorted(a.name for a in r.problem.actions) == ["grab--crate", "grab--transitarea"]
    assert names.action("grab--crate") == "grab"
    res = solve_problem(r.problem, timeout_s=30, names=r.names)
    assert res.status == "solved"
    assert [s.text() for s in res.plan] == ["grab(h, c1, d)"]


def test_either_init_fact_with_wrong_type_is_rejected():
    e = _err(EITHER_DOMAIN, EITHER_PROBLEM.replace("(in s1 d)", "(in t1 d)"))
    assert "t1" in e.message and "crate" in e.message


CLASH_DOMAIN = """(define (domain tiles)
  (:requirements :typing)
  (:types tile robot)
  (:predicates (up ?x - tile ?y - tile) (at ?r - robot ?x - tile) (open ?x - tile))
  (:action up :parameters (?r - robot ?x - tile ?y - tile)
    :precondition (and (at ?r ?x) (up ?y ?x) (open ?y))
    :effect (and (at ?r ?y) (not (at ?r ?x))))
  (:action open :parameters (?x - tile) :precondition (not (open ?x)) :effect (open ?x)))
"""
CLASH_PROBLEM = """(define (problem t1) (:domain tiles)
  (:objects t0 t1 - tile r - robot open - tile)
  (:init (at r t0) (up t1 t0) (up open t1))
  (:goal (and (at r open))))
"""


def test_name_clash_renamed_and_mapped_back():
    from tapas_mcp.planning.solver import solve_problem
    from tapas_mcp.planning.validate import validate_plan

    r = load_pddl(CLASH_DOMAIN, CLASH_PROBLEM)
    p = r.problem
    assert p.has_fluent("up-p") and p.has_action("up") and p.has_fluent("open-p")
    assert p.has_object("open-o")  # object 'open' clashes with action 'open'
    notes = " ".join(r.normalized.notes)
    assert "'up-p'" in notes and "'open-o'" in notes
    res = solve_problem(p, timeout_s=30, names=r.names)
    assert res.status == "solved", res
    texts = [s.text() for s in res.plan]
    assert "up(r, t1, open)" in texts and all("-o" not in t and "-p" not in t for t in texts)
    # the plan in original names validates; the goal report speaks original names too
    assert validate_plan(p, res.plan, names=r.names).valid
    bad = validate_plan(p, "(open t1)", names=r.names)
    assert bad.valid is False and bad.unsatisfied_goals == ["at(r, open)"]


CONST_DOMAIN = """(define (domain tyre)
  (:types tool hub - object)
  (:predicates (have ?x) (tight ?h) (loose ?h))
  (:action loosen :parameters (?h - hub) :precondition (and (have wrench) (tight ?h))
    :effect (and (loose ?h) (not (tight ?h)))))
"""
CONST_PROBLEM = """(define (problem t) (:domain tyre)
  (:objects wrench - tool h1 - hub)
  (:init (have wrench) (tight h1))
  (:goal (loose h1)))
"""


def test_undeclared_domain_constants_moved_from_problem():
    r = load_pddl(CONST_DOMAIN, CONST_PROBLEM)
    assert "(:constants wrench - tool)" in r.normalized.domain
    assert r.normalized.domain.count("\n") == CONST_DOMAIN.count("\n")  # line numbers kept
    assert any("wrench" in n and ":constants" in n for n in r.normalized.notes)
    assert r.problem.object("wrench").type.name == "tool"


def test_undeclared_domain_constant_without_problem_is_an_error():
    e = _err(CONST_DOMAIN)
    assert "'wrench'" in e.message and "loosen" in e.message and ":constants" in e.hint
    assert e.details["line"] == 4


def test_the_map_back_travels_with_the_result_not_on_the_problem():
    """The reader's renames come back through ``ParsedPDDL.names`` (passed as ``names=``), not as state on
    the UP problem: dropping the map reports the internal names, passing it the user's (issue 23)."""
    from tapas_mcp.planning.jobs import JOBS
    from tapas_mcp.planning.solver import solve_problem
    from tapas_mcp.planning.validate import validate_plan

    r = load_pddl(CLASH_DOMAIN, CLASH_PROBLEM)
    assert not [a for a in vars(r.problem) if a.startswith("_tapas")]  # nothing attached to UP's object
    with pytest.raises(Exception):  # frozen: the map of a result cannot be edited afterwards
        r.names.objects = {}
    dropped = solve_problem(r.problem, timeout_s=30)  # the map back left out: UP's internal names show
    assert dropped.status == "solved" and "up(r, t1, open-o)" in [s.text() for s in dropped.plan]
    kept = solve_problem(r.problem, timeout_s=30, names=r.names)
    assert "up(r, t1, open)" in [s.text() for s in kept.plan]
    assert validate_plan(r.problem, kept.plan, names=r.names).valid
    assert not validate_plan(r.problem, kept.plan).valid  # without the map, 'open' is no object of the problem
    # the sandbox jobs thread it themselves: plans and goal reports in the user's names
    job = JOBS["solve"]({"domain": CLASH_DOMAIN, "problem": CLASH_PROBLEM, "timeout_s": 30})
    assert "up(r, t1, open)" in [f"{s['action']}({', '.join(s['args'])})" for s in job["plan"]]
    bad = JOBS["validate"]({"domain": CLASH_DOMAIN, "problem": CLASH_PROBLEM, "plan": "(open t1)"})
    assert bad["unsatisfied_goals"] == ["at(r, open)"]
