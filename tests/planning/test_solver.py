"""Planner selection, status mapping, validation, quiet stdout (tapas_mcp.planning.solver/validate)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tapas_mcp.errors import InvalidInput
from tapas_mcp.planning.pddl_io import parse_pddl
from tapas_mcp.planning.planners import NAMES as PLANNERS
from tapas_mcp.planning.solver import choose_planner, solve_problem
from tapas_mcp.results import PlanStep
from tapas_mcp.planning.validate import parse_plan_text, validate_against_pddl, validate_plan

from test_pddl_io import BW_DOMAIN, BW_PROBLEM

REPO = Path(__file__).resolve().parents[2]

NUM_DOMAIN = """(define (domain nbw)
  (:requirements :strips :typing :numeric-fluents)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (holding ?x - block) (handempty))
  (:functions (size ?b - block))
  (:action pickup :parameters (?x - block)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action putdown :parameters (?x - block)
    :precondition (holding ?x)
    :effect (and (not (holding ?x)) (clear ?x) (handempty) (ontable ?x)))
  (:action stack :parameters (?b1 - block ?b2 - block)
    :precondition (and (holding ?b1) (clear ?b2) (< (size ?b1) (size ?b2)))
    :effect (and (not (holding ?b1)) (not (clear ?b2)) (clear ?b1) (handempty) (on ?b1 ?b2)))
  (:action unstack :parameters (?x - block ?y - block)
    :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (clear ?y) (not (clear ?x)) (not (handempty)) (not (on ?x ?y)))))
"""
NUM_PROBLEM = """(define (problem np) (:domain nbw)
  (:objects a b c - block)
  (:init (clear a) (clear b) (clear c) (ontable a) (ontable b) (ontable c) (handempty)
         (= (size a) 1) (= (size b) 2) (= (size c) 3))
  (:goal (and (on a b) (on b c))))
"""


#: the same, but stacking grows the lower block's size without a bound: not compilable to levels
NUM_UNBOUNDED_DOMAIN = NUM_DOMAIN.replace("(clear ?b1) (handempty) (on ?b1 ?b2)))",
                                          "(clear ?b1) (handempty) (on ?b1 ?b2) (increase (size ?b2) 1)))")
assert NUM_UNBOUNDED_DOMAIN != NUM_DOMAIN


@pytest.fixture(scope="module")
def nbw_unbounded():
    return parse_pddl(NUM_UNBOUNDED_DOMAIN, NUM_PROBLEM)


@pytest.fixture(scope="module")
def bw():
    return parse_pddl(BW_DOMAIN, BW_PROBLEM)


@pytest.fixture(scope="module")
def nbw():
    return parse_pddl(NUM_DOMAIN, NUM_PROBLEM)


# --------------------------------------------------------------------------------- selection
def test_classical_goes_to_fast_downward(bw):
    res = solve_problem(bw, timeout_s=30)
    assert res.status == "solved" and res.planner == "fast-downward"
    assert "classical" in res.planner_reason and "lama-first" in res.planner_reason
    assert [s.text() for s in res.plan] == ["pickup(b)", "stack(b, c)", "pickup(a)", "stack(a, b)"]
    assert res.length == 4 and res.cost == 4.0 and res.validation.valid is True
    assert res.planner_time_s is not None and res.total_time_s >= res.planner_time_s


def test_numeric_goes_to_enhsp(nbw_unbounded):
    cands, reason = choose_planner(nbw_unbounded)
    assert cands[0] == "enhsp" and "numeric" in reason
    res = solve_problem(nbw_unbounded, timeout_s=60)
    assert res.status == "solved" and res.planner == "enhsp", res
    assert "numeric" in res.planner_reason and res.validation.valid
    assert res.plan[-1].text() == "stack(a, b)"
    # why Fast Downward did not get it: the size is not bounded
    assert res.compiled is None
    assert "not compiled for Fast Downward: size is not known to be bounded" in res.planner_reason
    assert "stack increases size(b2) by 1" in res.planner_reason


def test_bounded_numeric_goes_to_fast_downward_on_the_compiled_problem(nbw):
    res = solve_problem(nbw, timeout_s=60)
    assert res.status == "solved" and res.planner == "fast-downward" and res.compiled == "bounded-integers", res
    assert "compiled to a classical problem" in res.planner_reason and res.validation.valid
    assert res.plan[-1].text() == "stack(a, b)" and all(len(s.args) <= 2 for s in res.plan)
    assert "size in 1..3" in res.message


def test_numeric_with_tamer_explicitly(nbw):
    res = solve_problem(nbw, planner="tamer", timeout_s=30)
    assert res.status == "solved" and res.planner == "tamer" and res.validation.valid


def test_fast_downward_does_not_take_numeric(nbw_unbounded):
    res = solve_problem(nbw_unbounded, planner="fast-downward", timeout_s=30)
    assert res.status == "unsupported" and "does not support" in res.message
    assert "fast-downward" in res.message and "compilation not applied: size" in res.message


def test_fast_downward_explicitly_on_a_bounded_numeric_problem_runs_on_its_compilation(nbw):
    res = solve_problem(nbw, planner="fast-downward-opt", timeout_s=30)
    assert res.status == "solved" and res.compiled == "bounded-integers" and res.length == 4
    assert "bounded-integer compilation" in res.planner_reason and res.validation.valid


def test_unknown_planner_lists_valid_names(bw):
    with pytest.raises(InvalidInput) as ei:
        solve_problem(bw, planner="lpg")
    assert all(n in ei.value.hint for n in PLANNERS)


def test_optimal_planner(bw):
    res = solve_problem(bw, planner="fast-downward-opt", timeout_s=30)
    assert res.status == "solved" and res.length == 4 and "optimal" in res.message


def test_fallback_when_first_numeric_planner_fails(nbw_unbounded, monkeypatch):
    from tapas_mcp.planning import solver

    real = solver._run

    def broken_enhsp(problem, name, timeout_s, params=None):
        if name == "enhsp":
            return None, 0.01, "FileNotFoundError: java"
        return real(problem, name, timeout_s, params)

    monkeypatch.setattr(solver, "_run", broken_enhsp)
    res = solve_problem(nbw_unbounded, timeout_s=30)
    assert res.status == "solved" and res.planner == "tamer"
    assert "falling back to tamer" in res.planner_reason


def test_fallback_from_the_compiled_problem_to_enhsp(nbw, monkeypatch):
    from tapas_mcp.planning import solver

    real = solver._run
    seen = []

    def broken_fd(problem, name, timeout_s, params=None):
        seen.append((name, any(f.type.is_real_type() for f in problem.fluents)))
        if name == "fast-downward":
            return None, 0.01, "RuntimeError: translator crashed"
        return real(problem, name, timeout_s, params)

    monkeypatch.setattr(solver, "_run", broken_fd)
    res = solve_problem(nbw, timeout_s=30)
    assert seen == [("fast-downward", False), ("enhsp", True)]  # FD got the compiled problem, ENHSP the original
    assert res.status == "solved" and res.planner == "enhsp" and res.compiled is None and res.validation.valid
    assert "falling back to enhsp" in res.planner_reason


# ------------------------------------------------------------------------------ status mapping
def test_unsolvable():
    prob = BW_PROBLEM.replace("(:goal (and (on a b) (on b c)))", "(:goal (and (on a b) (on b a)))")
    res = solve_problem(parse_pddl(BW_DOMAIN, prob), timeout_s=30)
    assert res.status == "unsolvable" and res.plan == []


def _gripper(n: int) -> tuple[str, str]:
    dom = """(define (domain gripper) (:requirements :strips)
      (:predicates (room ?r) (ball ?b) (gripper ?g) (at-robby ?r) (at ?b ?r) (free ?g) (carry ?o ?g))
      (:action move :parameters (?from ?to) :precondition (and (room ?from) (room ?to) (at-robby ?from))
        :effect (and (at-robby ?to) (not (at-robby ?from))))
      (:action pick :parameters (?obj ?room ?g)
        :precondition (and (ball ?obj) (room ?room) (gripper ?g) (at ?obj ?room) (at-robby ?room) (free ?g))
        :effect (and (carry ?obj ?g) (not (at ?obj ?room)) (not (free ?g))))
      (:action drop :parameters (?obj ?room ?g)
        :precondition (and (ball ?obj) (room ?room) (gripper ?g) (carry ?obj ?g) (at-robby ?room))
        :effect (and (at ?obj ?room) (free ?g) (not (carry ?obj ?g)))))"""
    balls = " ".join(f"b{i}" for i in range(n))
    init = " ".join(f"(ball b{i}) (at b{i} ra)" for i in range(n))
    goal = " ".join(f"(at b{i} rb)" for i in range(n))
    prob = f"""(define (problem g{n}) (:domain gripper) (:objects ra rb l r {balls})
      (:init (room ra) (room rb) (gripper l) (gripper r) (free l) (free r) (at-robby ra) {init})
      (:goal (and {goal})))"""
    return dom, prob


def test_timeout_on_hard_problem(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    dom, prob = _gripper(40)
    res = solve_problem(parse_pddl(dom, prob), planner="fast-downward-opt", timeout_s=2.0)
    assert res.status == "timeout", res
    assert res.total_time_s < 15
    assert list(tmp_path.iterdir()) == []  # Fast Downward's output.sas stays in its temporary directory


def test_bad_timeout(bw):
    with pytest.raises(InvalidInput):
        solve_problem(bw, timeout_s=0)


# ---------------------------------------------------------------------------------- validation
def test_plan_text_forms():
    a = parse_plan_text("(pickup b)\n(stack b c)\n")
    b = parse_plan_text("pickup(b)\nstack(b, c)\n")
    c = parse_plan_text("1. pickup b\n2. stack b c\n")
    d = parse_plan_text("0: (pickup b) [1]\n; comment\n\n1: (STACK b c) [1]\n; cost = 2 (unit cost)\n")
    assert [s.text() for s in a] == [s.text() for s in b] == [s.text() for s in c] == [s.text() for s in d]
    assert [s.index for s in d] == [0, 1]


def test_valid_plan(bw):
    v = validate_plan(bw, "(pickup b)\n(stack b c)\n(pickup a)\n(stack a b)")
    assert v.valid is True and v.failed_step is None and v.validator


def test_bad_step(bw):
    v = validate_plan(bw, "pickup(b)\nstack(b, c)\nstack(a, b)\n")
    assert v.valid is False and v.failed_step == 2
    assert "holding(a)" in v.reason


def test_missing_goal(bw):
    steps = [PlanStep(index=0, action="pickup", args=["b"]), PlanStep(index=1, action="stack", args=["b", "c"])]
    v = validate_plan(bw, steps)
    assert v.valid is False and v.failed_step is None
    assert v.unsatisfied_goals == ["on(a, b)"]


def test_unknown_action_object_arity_and_garbage(bw):
    assert validate_plan(bw, "(fly a)").failed_step == 0
    assert "unknown object" in validate_plan(bw, "(pickup zz)").reason
    v = validate_plan(bw, "(pickup b)\n(stack b)")
    assert v.failed_step == 1 and "takes 2 argument" in v.reason
    v = validate_plan(bw, "(pickup b\n")
    assert v.valid is False and "cannot read" in v.reason


def test_validate_against_pddl():
    assert validate_against_pddl(BW_DOMAIN, BW_PROBLEM, "(pickup b)\n(stack b c)\n(pickup a)\n(stack a b)").valid
    assert not validate_against_pddl(BW_DOMAIN, BW_PROBLEM, "(pickup b)").valid


def test_numeric_plan_validation(nbw):
    v = validate_plan(nbw, "(pickup b)\n(stack b a)")
    assert v.valid is False and v.failed_step == 1 and "size" in v.reason


# -------------------------------------------------------------------------------- quiet stdout
def test_nothing_reaches_stdout():
    """Parsing and running every planner in a fresh process writes nothing to fd 1."""
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_pddl_io import BW_DOMAIN, BW_PROBLEM
        from test_solver import NUM_DOMAIN, NUM_PROBLEM
        from tapas_mcp.planning.pddl_io import parse_pddl, write_pddl
        from tapas_mcp.planning.solver import solve_problem
        from tapas_mcp.planning.validate import validate_plan
        p = parse_pddl(BW_DOMAIN, BW_PROBLEM)
        write_pddl(p)
        out = [solve_problem(p, planner=n, timeout_s=30).status for n in ("auto", "fast-downward-opt", "enhsp", "tamer")]
        q = parse_pddl(NUM_DOMAIN, NUM_PROBLEM)
        out += [solve_problem(q, planner=n, timeout_s=30).status for n in ("auto", "tamer")]
        validate_plan(p, "(pickup a)")
        sys.stderr.write("STATUSES " + " ".join(out) + "\\n")
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, env=env, timeout=240,
                          cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    assert "STATUSES solved solved solved solved solved solved" in proc.stderr.decode()
    assert proc.stdout == b"", proc.stdout[:500]


# ----------------------------------------------------------------------------- job handlers
def test_job_handlers_in_process():
    from tapas_mcp.planning.jobs import JOBS
    from test_pddl_io import CLASH_DOMAIN, CLASH_PROBLEM

    r = JOBS["parse_pddl"]({"domain": CLASH_DOMAIN, "problem": CLASH_PROBLEM})
    assert r["summary"]["name"] and any("up-p" in n for n in r["notes"]) and r["names"]["objects"] == {"open-o": "open"}
    r = JOBS["solve"]({"domain": NUM_DOMAIN, "problem": NUM_PROBLEM, "planner": "auto", "timeout_s": 30})
    assert r["status"] == "solved" and r["planner"] == "fast-downward" and r["compiled"] == "bounded-integers"
    # the portfolio's second job: ENHSP on the original when the first runs FD on the compilation
    r = JOBS["solve"]({"domain": NUM_DOMAIN, "problem": NUM_PROBLEM, "planner": "fast-downward-hmax", "timeout_s": 30,
                       "slot": "second"})
    assert r["status"] == "solved" and r["planner"] == "enhsp" and r["compiled"] is None
    assert r["planner_reason"].startswith("second configuration")
    r = JOBS["solve"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM, "planner": "fast-downward-hmax", "slot": "second"})
    assert r["status"] == "solved" and r["planner"] == "fast-downward-hmax"
    r = JOBS["solve"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM, "planner": "nope"})
    assert r["error"]["code"] == "invalid_input"
    r = JOBS["validate"]({"domain": BW_DOMAIN, "problem": BW_PROBLEM, "plan": [{"index": 0, "action": "pickup", "args": ["b"]}]})
    assert r["valid"] is False and r["unsatisfied_goals"] == ["on(a, b)", "on(b, c)"]
    assert JOBS["parse_pddl"]({"domain": "(define"})["error"]["code"] == "pddl_error"


def test_grounding_explosion_refused_fast():
    import time

    dom = """(define (domain boom) (:requirements :strips :typing) (:types t) (:predicates (p ?a - t))
      (:action a8 :parameters (?a ?b ?c ?d ?e ?f ?g ?h - t) :precondition (p ?a) :effect (not (p ?h))))"""
    objs = " ".join(f"o{i}" for i in range(100))
    prob = f"(define (problem q) (:domain boom) (:objects {objs} - t) (:init (p o1)) (:goal (not (p o2))))"
    t = time.monotonic()
    res = solve_problem(parse_pddl(dom, prob), timeout_s=30)
    assert res.status == "error" and res.error.code == "too_large" and "a8: 1e+16" in res.message
    assert time.monotonic() - t < 5


# ------------------------------------------------------------------ IPC files as they are (issue 21)
ZENO_DOMAIN = """(define (domain zeno-untyped)
  (:requirements :strips)
  (:predicates (aircraft ?x) (person ?x) (city ?x) (flevel ?x) (at ?x ?c) (in ?p ?a) (fuel-level ?a ?l)
               (next ?l1 ?l2))
  (:action board :parameters (?p ?a ?c)
    :precondition (and (person ?p) (aircraft ?a) (city ?c) (at ?p ?c) (at ?a ?c))
    :effect (and (in ?p ?a) (not (at ?p ?c))))
  (:action debark :parameters (?p ?a ?c)
    :precondition (and (person ?p) (aircraft ?a) (city ?c) (in ?p ?a) (at ?a ?c))
    :effect (and (not (in ?p ?a)) (at ?p ?c)))
  (:action fly :parameters (?a ?c1 ?c2 ?l1 ?l2)
    :precondition (and (aircraft ?a) (city ?c1) (city ?c2) (flevel ?l1) (flevel ?l2) (at ?a ?c1)
                       (fuel-level ?a ?l1) (next ?l2 ?l1))
    :effect (and (not (at ?a ?c1)) (at ?a ?c2) (not (fuel-level ?a ?l1)) (fuel-level ?a ?l2)))
  (:action zoom :parameters (?a ?c1 ?c2 ?l1 ?l2 ?l3)
    :precondition (and (aircraft ?a) (city ?c1) (city ?c2) (flevel ?l1) (flevel ?l2) (flevel ?l3) (at ?a ?c1)
                       (fuel-level ?a ?l1) (next ?l2 ?l1) (next ?l3 ?l2))
    :effect (and (not (at ?a ?c1)) (at ?a ?c2) (not (fuel-level ?a ?l1)) (fuel-level ?a ?l3)))
  (:action refuel :parameters (?a ?c ?l ?l1)
    :precondition (and (aircraft ?a) (city ?c) (flevel ?l) (flevel ?l1) (fuel-level ?a ?l) (next ?l ?l1) (at ?a ?c))
    :effect (and (fuel-level ?a ?l1) (not (fuel-level ?a ?l)))))
"""


def _zeno_problem() -> str:
    planes, cities = ["plane1", "plane2"], [f"city{i}" for i in range(5)]
    levels, people = [f"fl{i}" for i in range(7)], [f"person{i}" for i in range(16)]
    init = [f"(aircraft {a})" for a in planes] + [f"(city {c})" for c in cities] + [f"(flevel {f})" for f in levels]
    init += [f"(person {p})" for p in people] + [f"(next {a} {b})" for a, b in zip(levels, levels[1:])]
    init += ["(at plane1 city0)", "(at plane2 city3)", "(fuel-level plane1 fl3)", "(fuel-level plane2 fl0)"]
    init += [f"(at {p} city{i % 5})" for i, p in enumerate(people)]
    goal = ["(at person0 city2)", "(at person6 city4)", "(at plane2 city0)"]
    return (f"(define (problem zeno) (:domain zeno-untyped) (:objects {' '.join(planes + cities + levels + people)})\n"
            f"  (:init {' '.join(init)})\n  (:goal (and {' '.join(goal)})))")


def test_untyped_six_parameter_action_is_estimated_from_static_preconditions():
    from tapas_mcp.planning.solver import MAX_GROUND_ACTIONS, grounding_estimate

    prob = parse_pddl(ZENO_DOMAIN, _zeno_problem())
    assert len(prob.all_objects) == 30 and 30 ** 6 > MAX_GROUND_ACTIONS  # the product of parameter domains
    est = dict(grounding_estimate(prob))
    # zoom: 2 aircraft x 5 x 5 cities x ?l1 with a predecessor (6) x ?l2 with both (5) x ?l3 with a successor (6)
    assert est["zoom"] == 2 * 5 * 5 * 6 * 5 * 6 and est["zoom"] < MAX_GROUND_ACTIONS
    assert est["board"] == 16 * 2 * 5
    res = solve_problem(prob, timeout_s=60)
    assert res.status == "solved" and res.validation.valid, res.message


LOGISTICS_2000_DOMAIN = """(define (domain logistics-strips)
  (:requirements :strips)
  (:predicates (OBJ ?obj) (TRUCK ?truck) (LOCATION ?loc) (CITY ?city)
               (at ?obj ?loc) (in ?obj1 ?obj) (in-city ?obj ?city) (link ?x ?x))
  (:action LOAD-TRUCK :parameters (?obj ?truck ?loc)
    :precondition (and (OBJ ?obj) (TRUCK ?truck) (LOCATION ?loc) (at ?truck ?loc) (at ?obj ?loc))
    :effect (and (not (at ?obj ?loc)) (in ?obj ?truck)))
  (:action UNLOAD-TRUCK :parameters (?obj ?truck ?loc)
    :precondition (and (OBJ ?obj) (TRUCK ?truck) (LOCATION ?loc) (at ?truck ?loc) (in ?obj ?truck))
    :effect (and (not (in ?obj ?truck)) (at ?obj ?loc)))
  (:action DRIVE-TRUCK :parameters (?truck ?loc-from ?loc-to ?city)
    :precondition (and (TRUCK ?truck) (LOCATION ?loc-from) (LOCATION ?loc-to) (CITY ?city) (link ?loc-from ?loc-to)
                       (at ?truck ?loc-from) (in-city ?loc-from ?city) (in-city ?loc-to ?city))
    :effect (and (not (at ?truck ?loc-from)) (at ?truck ?loc-to))))
"""
LOGISTICS_2000_PROBLEM = """(define (problem log1) (:domain logistics-strips)
  (:objects pkg truck1 a b c1)
  (:init (OBJ pkg) (TRUCK truck1) (LOCATION a) (LOCATION b) (CITY c1) (in-city a c1) (in-city b c1) (link a b)
         (at truck1 a) (at pkg a))
  (:goal (at pkg b)))
"""


def test_repeated_parameter_names_in_a_predicate_declaration_are_read():
    """IPC 2000 logistics declares (in ?obj ?obj): legal PDDL, the names carry no meaning."""
    from tapas_mcp.planning.pddl_io import load_pddl

    dom = LOGISTICS_2000_DOMAIN.replace("(in ?obj1 ?obj)", "(in ?obj ?obj)")
    loaded = load_pddl(dom, LOGISTICS_2000_PROBLEM)
    assert any("in declares a parameter name more than once" in n for n in loaded.normalized.notes)
    assert any("link declares" in n for n in loaded.normalized.notes)
    assert [p.name for p in loaded.problem.fluent("in").signature] == ["obj", "obj-2"]
    res = solve_problem(loaded.problem, timeout_s=30)
    assert res.status == "solved" and res.validation.valid
    assert [s.text() for s in res.plan] == ["load-truck(pkg, truck1, a)", "drive-truck(truck1, a, b, c1)",
                                            "unload-truck(pkg, truck1, b)"]


# ------------------------------------------------------- proven unsolvable apart from "gave up" (issue 23)
_HOLD_BOTH = BW_PROBLEM[:BW_PROBLEM.index("(:goal")] + "(:goal (and (holding a) (holding b))))"


def test_a_proof_is_reported_as_one_and_an_incomplete_search_is_not():
    problem = parse_pddl(BW_DOMAIN, _HOLD_BOTH)  # one hand, two blocks: no plan, every goal relaxed-reachable
    proof = solve_problem(problem, timeout_s=30)  # Fast Downward exhausts its search: UNSOLVABLE_PROVEN
    assert proof.status == "unsolvable" and proof.proven and "(proven)" in proof.message
    gave_up = solve_problem(problem, planner="tamer", timeout_s=30)  # Tamer: UNSOLVABLE_INCOMPLETELY
    assert gave_up.status == "unsolvable" and not gave_up.proven and "not proven" in gave_up.message
    from tapas_mcp.planning.solver import explain_result

    assert explain_result(gave_up, problem).error.details["proven"] is False
    assert gave_up.error.hint.startswith("not proven") and not explain_result(proof, problem).error.hint.startswith("not")


def test_auto_falls_back_when_a_planner_gives_up_and_keeps_its_answer_when_the_rest_fail(monkeypatch, bw):
    from types import SimpleNamespace

    from tapas_mcp.planning import solver

    def fake_run(statuses):
        def run(problem, name, timeout_s, params=None):
            st = statuses[name]
            if st == "RAISE":
                return None, 0.01, "RuntimeError: boom"
            return SimpleNamespace(status=SimpleNamespace(name=st), plan=None, metrics={}, log_messages=[]), 0.01, None
        return run

    monkeypatch.setattr(solver, "_run", fake_run({"fast-downward": "UNSOLVABLE_INCOMPLETELY",
                                                  "enhsp": "UNSOLVABLE_PROVEN", "tamer": "RAISE"}))
    res = solve_problem(bw, timeout_s=30)
    assert res.status == "unsolvable" and res.proven and res.planner == "enhsp"
    assert "fast-downward gave up without a plan (not a proof), falling back to enhsp" in res.planner_reason
    monkeypatch.setattr(solver, "_run", fake_run({"fast-downward": "UNSOLVABLE_INCOMPLETELY", "enhsp": "RAISE",
                                                  "tamer": "RAISE"}))
    res = solve_problem(bw, timeout_s=30)
    assert res.status == "unsolvable" and not res.proven and res.planner == "fast-downward"
    assert [a.outcome for a in res.attempts] == ["unsolvable", "error", "error"]
    monkeypatch.setattr(solver, "_run", fake_run({"fast-downward": "UNSOLVABLE_INCOMPLETELY", "enhsp": "RAISE",
                                                  "tamer": "RAISE"}))
    res = solve_problem(bw, planner="fast-downward", timeout_s=30)  # a named planner: no fallback
    assert res.status == "unsolvable" and not res.proven and len(res.attempts) == 1
