"""Bounded integers compiled to a classical problem (tapas_mcp.planning.compile_ints)."""

from __future__ import annotations

import pytest

from tapas_mcp.planning._up import make_engine, quiet_env
from tapas_mcp.planning.compile_ints import COMPILATION, compile_bounded_ints
from tapas_mcp.planning.pddl_io import parse_pddl
from tapas_mcp.planning.validate import check_up_plan

# A termes-style model written with an integer height fluent: a row of positions p1..p4 with the
# depot at p1; the robot moves between neighbours whose heights differ by at most 1, and places or
# removes a block on a neighbour whose height equals (is one above) its own. A constant guard keeps
# heights below (max-height).
TERMES_INT_DOMAIN = """(define (domain termes-int)
  (:requirements :typing :numeric-fluents :negative-preconditions)
  (:types position)
  (:predicates (at ?p - position) (neighbor ?a - position ?b - position) (is-depot ?p - position) (has-block))
  (:functions (height ?p - position) (max-height))
  (:action move
    :parameters (?from - position ?to - position)
    :precondition (and (at ?from) (neighbor ?from ?to)
                       (<= (height ?to) (+ (height ?from) 1)) (>= (+ (height ?to) 1) (height ?from)))
    :effect (and (not (at ?from)) (at ?to)))
  (:action place-block
    :parameters (?r - position ?p - position)
    :precondition (and (at ?r) (neighbor ?r ?p) (has-block) (= (height ?p) (height ?r))
                       (< (height ?p) (max-height)) (not (is-depot ?p)))
    :effect (and (increase (height ?p) 1) (not (has-block))))
  (:action remove-block
    :parameters (?r - position ?p - position)
    :precondition (and (at ?r) (neighbor ?r ?p) (not (has-block)) (= (height ?p) (+ (height ?r) 1)))
    :effect (and (decrease (height ?p) 1) (has-block)))
  (:action create-block
    :parameters (?p - position)
    :precondition (and (at ?p) (is-depot ?p) (not (has-block)))
    :effect (has-block))
  (:action destroy-block
    :parameters (?p - position)
    :precondition (and (at ?p) (is-depot ?p) (has-block))
    :effect (not (has-block))))
"""
TERMES_INT_PROBLEM = """(define (problem row4) (:domain termes-int)
  (:objects p1 p2 p3 p4 - position)
  (:init (at p1) (is-depot p1)
    (neighbor p1 p2) (neighbor p2 p1) (neighbor p2 p3) (neighbor p3 p2) (neighbor p3 p4) (neighbor p4 p3)
    (= (height p1) 0) (= (height p2) 0) (= (height p3) 0) (= (height p4) 0) (= (max-height) 3))
  (:goal (and (= (height p3) 2) (>= (height p4) 1) (not (has-block)))))
"""

COUNTER_DOMAIN = """(define (domain counter)
  (:requirements :typing :numeric-fluents)
  (:types item)
  (:predicates (done ?i - item))
  (:functions (count))
  (:action tick :parameters (?i - item) :precondition (not (done ?i))
    :effect (and (done ?i) (increase (count) 1))))
"""
COUNTER_PROBLEM = """(define (problem c) (:domain counter)
  (:objects a b - item)
  (:init (= (count) 0))
  (:goal (and (done a) (done b) (>= (count) 2))))
"""


@pytest.fixture(scope="module")
def termes():
    return parse_pddl(TERMES_INT_DOMAIN, TERMES_INT_PROBLEM)


def _fd(problem):
    with make_engine(problem, "fast-downward") as engine:
        return engine.solve(problem, timeout=60)


def _termes_up(max_height: int):
    """The same model built with UP, the heights declared as IntType(0, max_height) and no guard."""
    from unified_planning.shortcuts import (
        GE, LE, And, BoolType, Equals, Fluent, InstantaneousAction, IntType, Not, Object, Plus, Problem, UserType)

    quiet_env()
    pos = UserType("position")
    at = Fluent("at", BoolType(), p=pos)
    nb = Fluent("neighbor", BoolType(), a=pos, b=pos)
    depot = Fluent("is_depot", BoolType(), p=pos)
    has = Fluent("has_block", BoolType())
    height = Fluent("height", IntType(0, max_height), p=pos)
    move = InstantaneousAction("move", frm=pos, to=pos)
    f, t = move.parameters
    move.add_precondition(And(at(f), nb(f, t), LE(height(t), Plus(height(f), 1)), GE(Plus(height(t), 1), height(f))))
    move.add_effect(at(f), False)
    move.add_effect(at(t), True)
    place = InstantaneousAction("place_block", r=pos, p=pos)
    r, p = place.parameters
    place.add_precondition(And(at(r), nb(r, p), has(), Equals(height(p), height(r)), Not(depot(p))))
    place.add_increase_effect(height(p), 1)
    place.add_effect(has(), False)
    remove = InstantaneousAction("remove_block", r=pos, p=pos)
    r, p = remove.parameters
    remove.add_precondition(And(at(r), nb(r, p), Not(has()), Equals(height(p), Plus(height(r), 1))))
    remove.add_decrease_effect(height(p), 1)
    remove.add_effect(has(), True)
    create = InstantaneousAction("create_block", p=pos)
    create.add_precondition(And(at(create.p), depot(create.p), Not(has())))
    create.add_effect(has(), True)
    prob = Problem("termes_up")
    for fl, d in ((at, False), (nb, False), (depot, False), (has, False), (height, 0)):
        prob.add_fluent(fl, default_initial_value=d)
    prob.add_actions([move, place, remove, create])
    ps = [Object(f"p{i}", pos) for i in range(1, 5)]
    prob.add_objects(ps)
    prob.set_initial_value(at(ps[0]), True)
    prob.set_initial_value(depot(ps[0]), True)
    for a, b in zip(ps, ps[1:]):
        prob.set_initial_value(nb(a, b), True)
        prob.set_initial_value(nb(b, a), True)
    prob.add_goal(Equals(height(ps[2]), 2))
    prob.add_goal(Equals(height(ps[3]), 1))
    prob.add_goal(Not(has()))
    return prob


def test_termes_with_integer_heights_compiles_to_a_classical_problem(termes):
    comp = compile_bounded_ints(termes)
    assert comp.compiled, comp.reason
    assert comp.bounds == {"height": (0, 3), "max-height": (3, 3)}
    feats = set(comp.problem.kind.features)
    assert not feats & {"INT_FLUENTS", "REAL_FLUENTS", "NUMERIC_FLUENTS", "INCREASE_EFFECTS", "DECREASE_EFFECTS"}
    assert not any(f.type.is_int_type() or f.type.is_real_type() for f in comp.problem.fluents)
    levels = [o for o in comp.problem.all_objects if o.type.name == "level"]
    assert sorted(o.name for o in levels) == ["lv0", "lv1", "lv2", "lv3"]
    # height(p) = v became height_is(p, v); the place action reads its levels through extra parameters
    assert comp.problem.has_fluent("height_is") and comp.problem.has_fluent("succ")
    place = comp.problem.action("place-block")
    assert [p.name for p in place.parameters][:2] == ["r", "p"] and len(place.parameters) > 2
    assert COMPILATION in comp.summary() and "height in 0..3" in comp.summary()


def test_fast_downward_solves_the_compiled_problem_and_the_plan_is_valid_for_the_original(termes):
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator

    comp = compile_bounded_ints(termes)
    res = _fd(comp.problem)
    assert res.status.name == "SOLVED_SATISFICING" and res.plan.actions
    back = comp.map_back_plan(res.plan)
    validation, _ = check_up_plan(termes, back)
    assert validation.valid, validation.reason
    # step by step: the original action with the original parameters, and the level parameters are
    # the values of the fluents in the original state before the step
    sim = UPSequentialSimulator(termes)
    state = sim.get_initial_state()
    em = termes.environment.expression_manager
    height = termes.fluent("height")
    for compiled_ai, ai in zip(res.plan.actions, back.actions):
        mapped = comp.map_back_action_instance(compiled_ai)
        assert mapped.action is termes.action(compiled_ai.action.name) is ai.action
        n = len(ai.action.parameters)
        assert mapped.actual_parameters == compiled_ai.actual_parameters[:n] == ai.actual_parameters
        extra = compiled_ai.actual_parameters[n:]
        assert all(x.object().type.name == "level" for x in extra)
        if ai.action.name == "place-block":  # first level parameter: height(?p) before the step, then the new one
            p = ai.actual_parameters[1]
            before = state.get_value(em.FluentExp(height, [p])).constant_value()
            assert extra[0].object().name == f"lv{before}" and extra[-1].object().name == f"lv{before + 1}"
        state = sim.apply(state, ai)
        assert state is not None
    assert sim.is_goal(state)


def test_declared_integer_bounds_compile_without_guards():
    prob = _termes_up(3)
    comp = compile_bounded_ints(prob)
    assert comp.compiled, comp.reason
    assert comp.bounds == {"height": (0, 3)}
    res = _fd(comp.problem)
    assert res.status.name == "SOLVED_SATISFICING"
    assert check_up_plan(prob, comp.map_back_plan(res.plan))[0].valid
    # the bound is part of the semantics: with IntType(0, 1) a goal height of 2 has no plan
    low = _termes_up(1)
    comp_low = compile_bounded_ints(low)
    assert comp_low.compiled and comp_low.bounds == {"height": (0, 1)}
    assert _fd(comp_low.problem).status.name.startswith("UNSOLVABLE")


def test_an_unbounded_counter_is_not_compiled_and_says_why():
    comp = compile_bounded_ints(parse_pddl(COUNTER_DOMAIN, COUNTER_PROBLEM))
    assert not comp.compiled and comp.problem is None
    assert "count" in comp.reason and "tick" in comp.reason and "bounded" in comp.reason


def test_an_unguarded_increment_is_not_compiled():
    dom = TERMES_INT_DOMAIN.replace("(< (height ?p) (max-height))", "")
    comp = compile_bounded_ints(parse_pddl(dom, TERMES_INT_PROBLEM))
    assert not comp.compiled
    assert comp.reason.startswith("height is not known to be bounded") and "place-block" in comp.reason


def test_a_bound_through_a_modified_fluent_is_inferred_soundly():
    # the guard compares with a fluent that is itself assigned constants: its range is the constants'
    dom = TERMES_INT_DOMAIN.replace(
        "(:action create-block", "(:action raise-limit :parameters () :precondition (has-block)\n"
        "    :effect (assign (max-height) 2))\n  (:action create-block")
    prob = parse_pddl(dom, TERMES_INT_PROBLEM.replace("(not (has-block))))", "(not (has-block)) (= (max-height) 2)))"))
    comp = compile_bounded_ints(prob)
    assert comp.compiled and comp.bounds == {"height": (0, 3), "max-height": (2, 3)}
    # the assignment of a constant: the old level is deleted unless it is the new one
    res = _fd(comp.problem)
    plan = comp.map_back_plan(res.plan)
    assert "raise-limit" in [ai.action.name for ai in plan.actions] and check_up_plan(prob, plan)[0].valid
    # no conditional effects: the optimal configuration (LM-cut) takes the compiled problem too
    assert "CONDITIONAL_EFFECTS" not in comp.problem.kind.features
    with make_engine(comp.problem, "fast-downward-opt") as engine:
        opt = engine.solve(comp.problem, timeout=60)
    assert opt.status.name.startswith("SOLVED") and check_up_plan(prob, comp.map_back_plan(opt.plan))[0].valid


@pytest.mark.parametrize("change, why", [
    ("(= (max-height) 3)", "(= (max-height) 2.5)"),
])
def test_real_values_are_not_compiled(change, why):
    comp = compile_bounded_ints(parse_pddl(TERMES_INT_DOMAIN, TERMES_INT_PROBLEM.replace(change, why)))
    assert not comp.compiled and "non-integer" in comp.reason


def test_classical_problems_have_nothing_to_compile():
    from test_pddl_io import BW_DOMAIN, BW_PROBLEM

    comp = compile_bounded_ints(parse_pddl(BW_DOMAIN, BW_PROBLEM))
    assert not comp.compiled and "no numeric fluents" in comp.reason


# ------------------------------------------------------------------------------------ in solve
def test_solve_runs_fast_downward_on_the_compiled_termes_model_and_validates_on_the_original(termes):
    from tapas_mcp.planning.solver import solve_problem
    from tapas_mcp.planning.validate import validate_plan

    res = solve_problem(termes, timeout_s=60)
    assert res.status == "solved" and res.planner == "fast-downward" and res.compiled == COMPILATION, res
    assert res.validation.valid and "mapped back" in res.message
    # the plan is in the original actions and names: it validates on the original numeric problem
    assert {s.action for s in res.plan} <= {"move", "place-block", "remove-block", "create-block", "destroy-block"}
    assert all(not a.startswith("lv") for s in res.plan for a in s.args)
    assert validate_plan(termes, res.plan).valid
    assert "height in 0..3" in res.message


def test_solve_leaves_an_unbounded_counter_to_enhsp_with_the_reason():
    from tapas_mcp.planning.solver import solve_problem

    res = solve_problem(parse_pddl(COUNTER_DOMAIN, COUNTER_PROBLEM), timeout_s=60)
    assert res.status == "solved" and res.planner == "enhsp" and res.compiled is None, res
    assert "count is not known to be bounded" in res.planner_reason
    assert "tick increases count by 1" in res.planner_reason


def test_unsolvable_compiled_problem_is_reported_as_such():
    from tapas_mcp.planning.solver import solve_problem

    prob = TERMES_INT_PROBLEM.replace("(= (height p3) 2)", "(= (height p3) 4)")  # above max-height 3
    res = solve_problem(parse_pddl(TERMES_INT_DOMAIN, prob), timeout_s=60)
    assert res.status == "unsolvable" and res.compiled == COMPILATION
    assert "compiled problem" in res.message
    assert "the goal (height(p3) == 4) can never hold: height stays within 0..3" in res.message


def test_declared_bounds_survive_the_pddl_export_as_preconditions():
    """A UP-code model's IntType(0, 3) heights are written to PDDL as guards, so the PDDL version
    (what solve runs on) compiles with the same ranges, and means the same as the UP model."""
    from tapas_mcp.planning.model.summary import to_pddl

    prob = _termes_up(3)
    dom, pr = to_pddl(prob)
    assert "(<= (+ 1 (height ?p)) 3)" in dom and "(<= 0 (- (height ?p) 1))" in dom
    assert not prob.action("place_block").preconditions[1:]  # the model itself is untouched
    parsed = parse_pddl(dom, pr)
    comp = compile_bounded_ints(parsed)
    assert comp.compiled and comp.bounds == {"height": (0, 3)}
    res = _fd(comp.problem)
    plan = comp.map_back_plan(res.plan)
    assert check_up_plan(parsed, plan)[0].valid
    low_dom, low_pr = to_pddl(_termes_up(1))
    comp_low = compile_bounded_ints(parse_pddl(low_dom, low_pr))
    assert comp_low.compiled and comp_low.bounds == {"height": (0, 1)}


def test_comparisons_under_quantifiers_and_between_goal_fluents():
    dom = TERMES_INT_DOMAIN.replace(
        ":precondition (and (at ?p) (is-depot ?p) (not (has-block)))",
        ":precondition (and (at ?p) (is-depot ?p) (not (has-block)) (forall (?q - position) (< (height ?q) 3)))"
    ).replace(":requirements :typing", ":requirements :typing :universal-preconditions")
    goal = "(:goal (and (> (height p3) (height p4)) (not (= (height p4) 0)) (not (has-block))))"
    prob = parse_pddl(dom, TERMES_INT_PROBLEM[:TERMES_INT_PROBLEM.index("(:goal")] + goal + ")")
    comp = compile_bounded_ints(prob)
    assert comp.compiled, comp.reason
    res = _fd(comp.problem)
    assert res.status.name == "SOLVED_SATISFICING"
    plan = comp.map_back_plan(res.plan)
    assert check_up_plan(prob, plan)[0].valid


def _termes_as_integers(gt_problem: str) -> str:
    """An LLM+P termes ground-truth problem (numb objects, (height ?p ?n) atoms) written for the
    integer-height model above, the way a model that keeps heights as integers reads it."""
    import re

    init = gt_problem[gt_problem.index("(:init"):gt_problem.index("(:goal")]
    goal = gt_problem[gt_problem.index("(:goal"):]
    positions = re.findall(r"\b(pos-\d+-\d+) - position", gt_problem)
    levels = re.findall(r"\b(n\d+) - numb", gt_problem)
    heights = dict(re.findall(r"\(height (pos-\d+-\d+) n(\d+)\)", init))
    facts = [f"(at {p})" for p in re.findall(r"\(at (pos-\d+-\d+)\)", init)]
    facts += [f"(is-depot {p})" for p in re.findall(r"\(IS-DEPOT (pos-\d+-\d+)\)", init)]
    facts += [f"(neighbor {a} {b})" for a, b in re.findall(r"\(NEIGHBOR (pos-\d+-\d+) (pos-\d+-\d+)\)", init)]
    facts += [f"(= (height {p}) {heights.get(p, 0)})" for p in positions] + [f"(= (max-height) {len(levels) - 1})"]
    goals = [f"(= (height {p}) {n})" for p, n in re.findall(r"\(height (pos-\d+-\d+) n(\d+)\)", goal)]
    goals += ["(not (has-block))"] if "(not (has-block))" in goal else []
    return (f"(define (problem termes-int) (:domain termes-int) (:objects {' '.join(positions)} - position)\n"
            f"  (:init {' '.join(facts)})\n  (:goal (and {' '.join(goals)})))")


def test_llmp_termes_p04_with_integer_heights_is_solved_by_fast_downward(llmp_dir):
    """Measured here: Fast Downward on the compilation 0.3-0.5 s (p05: 8-18 s); ENHSP on the numeric
    model: no plan in 60 s for either. Not a timed test."""
    from tapas_mcp.planning.solver import solve_problem

    prob = parse_pddl(TERMES_INT_DOMAIN, _termes_as_integers((llmp_dir / "termes/problems/p04.pddl").read_text()))
    res = solve_problem(prob, timeout_s=120)
    assert res.status == "solved" and res.planner == "fast-downward" and res.compiled == COMPILATION, res.message
    assert res.validation.valid and "height in 0..4" in res.message
