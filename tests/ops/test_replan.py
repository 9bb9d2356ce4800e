"""Re-planning from observed world facts, goal atoms, and the shared atom normalisation.

The blocksworld test closes the loop for real: a tower in the pybullet tabletop is knocked over,
its facts become the model's new initial state, the new plan is executed with the world's skills,
and the goal is checked from the facts the world computes from geometry.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import InvalidInput
from tapas_mcp.ops import planning_ops
from tapas_mcp.ops.replan import WORLD_FACT_PREDICATES, model_goal_atoms, replan_from_facts, world_atom
from tapas_mcp.ops.runtime import Runtime

pytestmark = pytest.mark.anyio
DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"

# Blocksworld in the classic spelling (ontable, arm-empty) plus two predicates no world observes:
# colours and a static size order that constrains stacking.
DOMAIN = """
(define (domain bw-colours)
  (:requirements :strips :typing)
  (:types block colour)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (holding ?x - block)
               (arm-empty) (colour-of ?x - block ?c - colour) (smaller ?x - block ?y - block))
  (:action pick-up :parameters (?b - block)
    :precondition (and (clear ?b) (ontable ?b) (arm-empty))
    :effect (and (holding ?b) (not (ontable ?b)) (not (clear ?b)) (not (arm-empty))))
  (:action put-down :parameters (?b - block)
    :precondition (holding ?b)
    :effect (and (ontable ?b) (clear ?b) (arm-empty) (not (holding ?b))))
  (:action stack :parameters (?b - block ?u - block)
    :precondition (and (holding ?b) (clear ?u) (smaller ?b ?u))
    :effect (and (on ?b ?u) (clear ?b) (arm-empty) (not (holding ?b)) (not (clear ?u))))
  (:action unstack :parameters (?b - block ?u - block)
    :precondition (and (on ?b ?u) (clear ?b) (arm-empty))
    :effect (and (holding ?b) (clear ?u) (not (on ?b ?u)) (not (clear ?b)) (not (arm-empty)))))
"""

# the tabletop's "stacked" scenario: red on green on blue, yellow beside; goal: the tower on yellow
PROBLEM = """
(define (problem restack) (:domain bw-colours)
  (:objects red green blue yellow - block c-red c-yellow - colour)
  (:init (on green blue) (on red green) (ontable blue) (ontable yellow) (clear red) (clear yellow) (arm-empty)
         (colour-of red c-red) (colour-of yellow c-yellow)
         (smaller red green) (smaller green blue) (smaller blue yellow) (smaller red blue) (smaller red yellow)
         (smaller green yellow))
  (:goal (and (on blue yellow) (on green blue) (on red green))))
"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _pddl_ws(rt, domain: str = DOMAIN, problem: str = PROBLEM) -> str:
    ws = rt.store.create("replan test").id
    rt.store.commit(ws, "domain_pddl", domain, author="client")
    rt.store.commit(ws, "problem_pddl", problem, author="client")
    return ws


def test_world_atom_normalisation():
    assert world_atom("(On_Table  A)") == "(on-table a)"
    assert world_atom(" ( ontable   blue_block ) ") == "(on-table blue-block)"
    assert world_atom("(hand_empty)") == world_atom("(arm-empty)") == world_atom("(HANDEMPTY)") == "(handempty)"
    assert world_atom("(is_open fridge)") == "(is-open fridge)"
    assert world_atom("(not (on a b))") == "(not (on a b))"
    assert world_atom("(>= (battery r1) 2.5)") == "(>= (battery r1) 2.5)"
    for bad in ("on a b", "(on a", "(on a b))", "", "(a)(b)"):
        with pytest.raises(InvalidInput):
            world_atom(bad)
    with pytest.raises(InvalidInput):
        world_atom(None)  # type: ignore[arg-type]


def test_vocabulary_covers_what_the_worlds_report(wm):
    """Every predicate the worlds emit is in WORLD_FACT_PREDICATES (else replan would miss it)."""
    seen: dict[str, set[str]] = {"tabletop": set(), "kitchen": set()}
    for world, scenario in (("tabletop", "stacked"), ("kitchen", "default"), ("kitchen", "on_table")):
        state, _ = wm.reset(world, scenario, 0)
        seen[world] |= {world_atom(f)[1:-1].split()[0] for f in state.facts}
    res, _ = wm.execute("tabletop", "pick", ["red"])
    seen["tabletop"] |= {world_atom(f)[1:-1].split()[0] for f in res.facts}
    for world, preds in seen.items():
        assert preds <= WORLD_FACT_PREDICATES[world], (world, preds - WORLD_FACT_PREDICATES[world])


async def test_goal_atoms_of_pddl_and_code_workspaces(rt):
    g = await model_goal_atoms(rt, _pddl_ws(rt))
    assert g.source == "pddl" and g.atoms == ["(on blue yellow)", "(on green blue)", "(on red green)"]
    assert g.negative == [] and g.unmapped == []
    numeric = PROBLEM.replace("(:goal (and (on blue yellow)",
                              "(:goal (and (not (holding red)) (or (clear red) (clear blue)) (on blue yellow)")
    g = await model_goal_atoms(rt, _pddl_ws(rt, problem=numeric))
    assert g.negative == ["(holding red)"]  # atoms that must be false
    assert g.unmapped == ["(or (clear red) (clear blue))"] and "(on blue yellow)" in g.atoms
    # a UP code workspace: its goal via the PDDL export, in the worlds' spelling
    ws = rt.store.create("code").id
    for stage in ("domain", "initial_state", "goal"):
        rt.store.commit(ws, stage, (DEMO / f"{stage}.py").read_text(encoding="utf-8"), author="client")
    g = await model_goal_atoms(rt, ws)
    assert g.source == "code"
    assert g.atoms == ["(on-table blue-block)", "(on red-block blue-block)", "(on green-block red-block)"]


async def test_knocked_over_tower_is_replanned_from_the_observed_state(rt, wm):
    ws = _pddl_ws(rt)
    first = await planning_ops.solve(rt, workspace=ws)
    assert first.result.status == "solved" and first.result.plan[0].action == "unstack"
    # the world: the "stacked" scenario plus a block the model does not know
    blocks = [{"name": "blue", "color": "blue", "x": 0.5, "y": 0.0}, {"name": "green", "on": "blue"},
              {"name": "red", "on": "green"}, {"name": "yellow", "x": 0.5, "y": -0.2},
              {"name": "purple", "color": "pink", "x": 0.64, "y": 0.29}]
    wm.reset("tabletop", "custom", 0, options={"blocks": blocks})
    state = wm.disturb("tabletop", "green", [0.0, 1.5, 0.0], steps=480)
    facts = state.facts
    assert "(on red green)" not in facts and "(on green blue)" not in facts  # the tower fell

    rp = await replan_from_facts(rt, ws, facts, world="tabletop")
    assert rp.status == "solved", rp.reason
    init = set(rp.init_atoms)
    assert {"(ontable red)", "(ontable green)", "(ontable blue)", "(arm-empty)"} <= init  # model spelling
    assert "(on red green)" not in init and "(on green blue)" not in init  # stale atoms replaced
    assert "(smaller red green)" in rp.kept_static and "(colour-of red c-red)" in rp.kept_static
    assert set(rp.kept_static) <= init and not any(a.startswith(("(on ", "(clear")) for a in rp.kept_static)
    assert sorted(rp.dropped_facts) == ["(clear purple)", "(on-table purple)"]
    assert any("no object purple" in n for n in rp.notes)
    assert set(rp.observed_predicates) == {"on", "ontable", "clear", "holding", "arm-empty"}
    # the new plan starts from the fallen blocks (no unstacking) and is recorded in the workspace
    assert [s.action for s in rp.steps] == ["pick-up", "stack"] * 3
    rec = rt.store.latest_plan(ws)
    assert rec.id == rp.plan_id and "re-planned from" in rec.result.message
    assert rt.store.current_versions(ws) == {"domain_pddl": 1, "problem_pddl": 1}  # model not rewritten

    # execute it with the world's skills; the goal must hold in the facts computed from geometry
    for step in rp.steps:
        res, _ = wm.execute("tabletop", step.action.replace("-", "_"), step.args)
        assert res.success, (step, res.error, res.observation)
    goal = await model_goal_atoms(rt, ws)
    world = {world_atom(f) for f in wm.facts("tabletop")}
    assert set(goal.atoms) <= world


async def test_unmappable_and_bad_facts(rt):
    ws = _pddl_ws(rt)
    # a world whose blocks are named differently: nothing of the goal can be observed
    other = ["(on-table b1)", "(clear b1)", "(handempty)"]
    rp = await replan_from_facts(rt, ws, other)
    assert rp.status == "unmappable" and rp.plan_id is None
    assert "red" in rp.reason and "b1" in rp.reason
    assert "(on-table b1)" in rp.dropped_facts
    # an object of the wrong type is dropped, not mapped
    rp = await replan_from_facts(rt, ws, ["(on-table c-red)", "(handempty)"])
    assert rp.status == "unmappable" and any("c-red is a colour" in n for n in rp.notes)
    with pytest.raises(InvalidInput):
        await replan_from_facts(rt, ws, [])
    with pytest.raises(InvalidInput):
        await replan_from_facts(rt, ws, ["(on a"])
    with pytest.raises(InvalidInput):
        await replan_from_facts(rt, ws, "(on a b)")  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="unknown world"):
        await replan_from_facts(rt, ws, ["(handempty)"], world="mars")


async def test_unsolvable_from_the_observed_state_and_goal_already_true(rt):
    ws = _pddl_ws(rt)
    # without the static (smaller blue yellow) no plan puts blue on yellow: the kept static atoms matter
    ws2 = _pddl_ws(rt, problem=PROBLEM.replace("(smaller blue yellow)", ""))
    fallen = ["(on-table red)", "(on-table green)", "(on-table blue)", "(on-table yellow)", "(clear red)",
              "(clear green)", "(clear blue)", "(clear yellow)", "(handempty)"]
    rp = await replan_from_facts(rt, ws2, fallen)
    assert rp.status == "unsolvable" and rp.plan_id is None and rp.reason
    # the goal already holds in the observed state: solved with an empty plan
    done = ["(on blue yellow)", "(on green blue)", "(on red green)", "(on-table yellow)", "(clear red)",
            "(handempty)"]
    rp = await replan_from_facts(rt, ws, done)
    assert rp.status == "solved" and rp.steps == []


async def test_kitchen_vocabulary_and_table_translation(rt):
    """A kitchen-like domain in its own spelling (isopen, in, kitchen_table) maps onto the kitchen's facts."""
    domain = """
    (define (domain k) (:requirements :strips :typing)
      (:types item place - object container - place)
      (:predicates (isopen ?c - container) (in ?i - item ?c - container) (on ?i - item ?p - place)
                   (holding ?i - item) (handempty) (near ?p - place))
      (:action walk :parameters (?p - place) :precondition (handempty) :effect (near ?p))
      (:action walk-holding :parameters (?p - place ?i - item) :precondition (holding ?i) :effect (near ?p))
      (:action open :parameters (?c - container) :precondition (and (near ?c) (handempty)) :effect (isopen ?c))
      (:action grab :parameters (?i - item ?c - container)
        :precondition (and (near ?c) (isopen ?c) (in ?i ?c) (handempty))
        :effect (and (holding ?i) (not (in ?i ?c)) (not (handempty))))
      (:action put :parameters (?i - item ?p - place)
        :precondition (and (holding ?i) (near ?p)) :effect (and (on ?i ?p) (handempty) (not (holding ?i)))))
    """
    problem = """
    (define (problem p) (:domain k) (:objects pie - item fridge - container kitchen_table - place)
      (:init (in pie fridge) (handempty))
      (:goal (on pie kitchen_table)))
    """
    ws = _pddl_ws(rt, domain, problem)
    facts = ["(closed fridge)", "(closed microwave)", "(inside pie fridge)", "(inside salmon fridge)",
             "(near fridge)", "(handempty)"]
    rp = await replan_from_facts(rt, ws, facts, world="kitchen")
    assert rp.status == "solved", rp.reason
    assert {"(in pie fridge)", "(near fridge)", "(handempty)"} <= set(rp.init_atoms)
    assert [s.action for s in rp.steps][:2] == ["open", "grab"]  # already near the fridge
    assert "(inside salmon fridge)" in rp.dropped_facts and "(closed fridge)" in rp.dropped_facts
    # the world calls it "table"; the model's kitchen_table is the same object (kitchen alias)
    facts2 = ["(closed fridge)", "(on pie table)", "(near table)", "(handempty)"]
    rp = await replan_from_facts(rt, ws, facts2, world="kitchen")
    assert rp.status == "solved" and rp.steps == [] and "(on pie kitchen_table)" in rp.init_atoms


async def test_world_names_map_onto_longer_model_names_by_type(rt):
    """The demo model names blocks red_block/... and colours red/...: the world's ``red`` is the block."""
    ws = rt.store.create("code").id
    for stage in ("domain", "initial_state", "goal"):
        rt.store.commit(ws, stage, (DEMO / f"{stage}.py").read_text(encoding="utf-8"), author="client")
    facts = ["(on-table red)", "(on-table green)", "(on-table blue)", "(clear red)", "(clear green)", "(clear blue)",
             "(handempty)"]
    rp = await replan_from_facts(rt, ws, facts, world="tabletop")
    assert rp.status == "solved", rp.reason
    assert {"(on_table red_block)", "(clear green_block)", "(hand_empty)"} <= set(rp.init_atoms)
    assert "(has_colour red_block red)" in rp.kept_static and "(= (size red_block) 2)" in rp.kept_static
    assert [s.text() for s in rp.steps] == ["pick_up(red_block)", "stack(red_block, blue_block)",
                                            "pick_up(green_block)", "stack(green_block, red_block)"]


async def test_names_the_pddl_normaliser_renames_come_back_in_the_model_spelling(rt):
    """Predicate ``open`` clashes with action ``open`` (UP has one namespace): the solver renames it
    internally; the re-plan's init and steps keep the model's names."""
    domain = """
    (define (domain k2) (:requirements :strips :typing)
      (:types item container)
      (:predicates (open ?c - container) (in ?i - item ?c - container) (holding ?i - item) (handempty))
      (:action open :parameters (?c - container) :precondition (handempty) :effect (open ?c))
      (:action grab :parameters (?i - item ?c - container) :precondition (and (open ?c) (in ?i ?c) (handempty))
        :effect (and (holding ?i) (not (in ?i ?c)) (not (handempty)))))
    """
    problem = """
    (define (problem p2) (:domain k2) (:objects pie - item fridge - container)
      (:init (in pie fridge) (handempty) (open fridge)) (:goal (holding pie)))
    """
    ws = _pddl_ws(rt, domain, problem)
    rp = await replan_from_facts(rt, ws, ["(closed fridge)", "(inside pie fridge)", "(handempty)"], world="kitchen")
    assert rp.status == "solved", rp.reason
    assert "(open fridge)" not in rp.init_atoms  # the world says the fridge is closed
    assert [s.text() for s in rp.steps] == ["open(fridge)", "grab(pie, fridge)"]
    assert (await model_goal_atoms(rt, ws)).atoms == ["(holding pie)"]


async def test_a_predicate_the_world_uses_with_another_arity_is_kept(rt):
    domain = """
    (define (domain two-arms) (:requirements :strips :typing)
      (:types robot block)
      (:predicates (holding ?r - robot ?b - block) (ontable ?b - block) (free ?r - robot))
      (:action drop :parameters (?r - robot ?b - block) :precondition (holding ?r ?b)
        :effect (and (ontable ?b) (free ?r) (not (holding ?r ?b)))))
    """
    problem = """
    (define (problem p3) (:domain two-arms) (:objects r1 - robot red blue - block)
      (:init (holding r1 red) (ontable blue)) (:goal (and (ontable red) (ontable blue))))
    """
    ws = _pddl_ws(rt, domain, problem)
    rp = await replan_from_facts(rt, ws, ["(holding red)", "(on-table blue)", "(clear blue)"], world="tabletop")
    assert rp.status == "solved", rp.reason
    assert "(holding r1 red)" in rp.kept_static and "holding" not in rp.observed_predicates
    assert "(holding red)" in rp.dropped_facts and any("takes 2 argument" in n for n in rp.notes)
    assert [s.text() for s in rp.steps] == ["drop(r1, red)"]
