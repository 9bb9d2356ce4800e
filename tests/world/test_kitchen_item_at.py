"""The kitchen task with a model whose ONLY location predicate is ``item_at(item, place)`` (plus the
usual fridge/microwave/heated predicates). The world has no predicate of that name; ``item_at`` is
the world's ``inside`` for containers and ``on`` for surfaces because the model's initial
``item_at`` atoms agree with the world's facts after the reset (issue 20, correspondence by
extension): its goal atoms are judged by geometry, and re-planning reads the world's facts back
into ``item_at``. A real pybullet world, no LLM (``use_llm=False``).
"""

from __future__ import annotations

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.ops import execution_ops, planning_ops
from tapas_mcp.ops.execution_ops import ExecutionRequest
from tapas_mcp.ops.replan import replan_from_facts
from tapas_mcp.ops.runtime import Runtime

pytestmark = pytest.mark.anyio

DOMAIN = """
(define (domain kitchen-item-at)
 (:requirements :strips :typing)
 (:types item place - object container surface - place appliance - container)
 (:predicates (item_at ?i - item ?p - place) (door_open ?c - container) (door_closed ?c - container)
              (holding ?i - item) (hand_free) (appliance_on ?a - appliance) (is_heated ?i - item))
 (:action open_door :parameters (?c - container)
  :precondition (door_closed ?c) :effect (and (door_open ?c) (not (door_closed ?c))))
 (:action close_door :parameters (?c - container)
  :precondition (door_open ?c) :effect (and (door_closed ?c) (not (door_open ?c))))
 (:action take_out :parameters (?i - item ?c - container)
  :precondition (and (door_open ?c) (item_at ?i ?c) (hand_free))
  :effect (and (holding ?i) (not (item_at ?i ?c)) (not (hand_free))))
 (:action put_inside :parameters (?i - item ?c - container)
  :precondition (and (door_open ?c) (holding ?i))
  :effect (and (item_at ?i ?c) (hand_free) (not (holding ?i))))
 (:action take_from_surface :parameters (?i - item ?s - surface)
  :precondition (and (item_at ?i ?s) (hand_free))
  :effect (and (holding ?i) (not (item_at ?i ?s)) (not (hand_free))))
 (:action put_on_surface :parameters (?i - item ?s - surface)
  :precondition (holding ?i)
  :effect (and (item_at ?i ?s) (hand_free) (not (holding ?i))))
 (:action switch_on :parameters (?a - appliance)
  :precondition (door_closed ?a) :effect (appliance_on ?a))
 (:action heat :parameters (?i - item ?a - appliance)
  :precondition (and (item_at ?i ?a) (door_closed ?a) (appliance_on ?a))
  :effect (is_heated ?i)))
"""

PROBLEM = """
(define (problem heat-salmon-serve-pie) (:domain kitchen-item-at)
 (:objects fridge - container microwave - appliance kitchen_table counter - surface salmon pie - item)
 (:init (door_closed fridge) (door_closed microwave) (item_at salmon fridge) (item_at pie fridge) (hand_free))
 (:goal (and (item_at pie kitchen_table) (item_at salmon kitchen_table) (is_heated salmon))))
"""

# the same model as UP code (the stages a generated model is stored in): the goal is read via its PDDL export
UP_DOMAIN = """
from unified_planning.shortcuts import *

Item = UserType("Item")
Place = UserType("Place")
Container = UserType("Container", Place)
Surface = UserType("Surface", Place)
Appliance = UserType("Appliance", Container)

item_at = Fluent("item_at", BoolType(), i=Item, p=Place)
door_open = Fluent("door_open", BoolType(), c=Container)
holding = Fluent("holding", BoolType(), i=Item)
hand_free = Fluent("hand_free", BoolType())
appliance_on = Fluent("appliance_on", BoolType(), a=Appliance)
is_heated = Fluent("is_heated", BoolType(), i=Item)

open_door = InstantaneousAction("open_door", c=Container)
open_door.add_precondition(Not(door_open(open_door.c)))
open_door.add_effect(door_open(open_door.c), True)
close_door = InstantaneousAction("close_door", c=Container)
close_door.add_precondition(door_open(close_door.c))
close_door.add_effect(door_open(close_door.c), False)
take_out = InstantaneousAction("take_out", i=Item, c=Container)
i, c = take_out.i, take_out.c
take_out.add_precondition(door_open(c))
take_out.add_precondition(item_at(i, c))
take_out.add_precondition(hand_free())
take_out.add_effect(holding(i), True)
take_out.add_effect(item_at(i, c), False)
take_out.add_effect(hand_free(), False)
put_inside = InstantaneousAction("put_inside", i=Item, c=Container)
i, c = put_inside.i, put_inside.c
put_inside.add_precondition(door_open(c))
put_inside.add_precondition(holding(i))
put_inside.add_effect(item_at(i, c), True)
put_inside.add_effect(hand_free(), True)
put_inside.add_effect(holding(i), False)
put_on_surface = InstantaneousAction("put_on_surface", i=Item, s=Surface)
put_on_surface.add_precondition(holding(put_on_surface.i))
put_on_surface.add_effect(item_at(put_on_surface.i, put_on_surface.s), True)
put_on_surface.add_effect(hand_free(), True)
put_on_surface.add_effect(holding(put_on_surface.i), False)
switch_on = InstantaneousAction("switch_on", a=Appliance)
switch_on.add_precondition(Not(door_open(switch_on.a)))
switch_on.add_effect(appliance_on(switch_on.a), True)
heat = InstantaneousAction("heat", i=Item, a=Appliance)
heat.add_precondition(item_at(heat.i, heat.a))
heat.add_precondition(Not(door_open(heat.a)))
heat.add_precondition(appliance_on(heat.a))
heat.add_effect(is_heated(heat.i), True)

problem = Problem("kitchen_item_at")
for f in (item_at, door_open, holding, appliance_on, is_heated):
    problem.add_fluent(f, default_initial_value=False)
problem.add_fluent(hand_free, default_initial_value=True)
for a in (open_door, close_door, take_out, put_inside, put_on_surface, switch_on, heat):
    problem.add_action(a)
"""
UP_INITIAL = """
fridge = Object("fridge", Container)
microwave = Object("microwave", Appliance)
kitchen_table = Object("kitchen_table", Surface)
counter = Object("counter", Surface)
salmon = Object("salmon", Item)
pie = Object("pie", Item)
problem.add_objects([fridge, microwave, kitchen_table, counter, salmon, pie])
problem.set_initial_value(item_at(salmon, fridge), True)
problem.set_initial_value(item_at(pie, fridge), True)
"""
UP_GOAL = """
problem.add_goal(item_at(pie, kitchen_table))
problem.add_goal(item_at(salmon, kitchen_table))
problem.add_goal(is_heated(salmon))
"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def _workspace(rt, problem: str = PROBLEM) -> str:
    out = await planning_ops.solve(rt, domain_pddl=DOMAIN, problem_pddl=problem)
    assert out.result.status == "solved", out.result
    return out.workspace


async def test_every_goal_atom_is_judged_by_geometry(rt, wm):
    ws = await _workspace(rt)
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False, use_llm=False), worlds=wm)
    assert res.status == "success", res.message
    by = {a.goal: a for a in res.goal.atoms}
    assert by["(item_at pie kitchen_table)"].world_atom == "(on pie table)"
    assert by["(item_at salmon kitchen_table)"].world_atom == "(on salmon table)"
    assert by["(is_heated salmon)"].world_atom == "(heated salmon)"
    assert all(a.judged_by == "geometry" and a.holds for a in res.goal.atoms), res.goal.atoms
    assert "by extension: 2/2 initial facts agree" in by["(item_at pie kitchen_table)"].mapping
    assert res.goal.unverified == []


async def test_a_up_code_model_is_judged_by_geometry_too(rt, wm):
    ws = rt.store.create("kitchen item_at (UP code)").id
    for stage, code in (("domain", UP_DOMAIN), ("initial_state", UP_INITIAL), ("goal", UP_GOAL)):
        rt.store.commit(ws, stage, code, author="client")
    out = await planning_ops.solve(rt, workspace=ws)
    assert out.result.status == "solved", out.result
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False, use_llm=False), worlds=wm)
    assert res.status == "success", res.message
    by = {a.goal: a for a in res.goal.atoms}
    assert by["(item_at pie kitchen_table)"].world_atom == "(on pie table)", by
    assert all(a.judged_by == "geometry" and a.holds for a in res.goal.atoms), res.goal.atoms
    assert "by extension: 2/2 initial facts agree" in by["(item_at salmon kitchen_table)"].mapping


def _move_pie(wm, near_pie: str, put: str, where: str) -> None:
    for skill, args in (("walk_to", [near_pie]), ("grab", ["pie"]), ("walk_to", [where]), (put, ["pie", where])):
        res, _ = wm.execute("kitchen", skill, args)
        assert res.success, (skill, res.error, res.observation)


async def test_replanning_reads_the_worlds_facts_back_into_item_at(rt, wm):
    from tapas_mcp.agents.execution import WorldView

    ws = await _workspace(rt)
    state, _ = wm.reset("kitchen", "default", 0)
    kinds = WorldView.of("kitchen", [], state).kinds
    for skill, args in (("walk_to", ["fridge"]), ("open", ["fridge"])):
        assert wm.execute("kitchen", skill, args)[0].success
    _move_pie(wm, "fridge", "put_on", "table")  # the perturbation: the pie is on the table, the fridge open
    facts = wm.facts("kitchen")
    assert "(on pie table)" in facts and "(inside salmon fridge)" in facts

    rp = await replan_from_facts(rt, ws, facts, world="kitchen", reset_facts=state.facts, kinds=kinds)
    assert rp.status == "solved", rp.reason
    init = set(rp.init_atoms)
    assert {"(item_at pie kitchen_table)", "(item_at salmon fridge)", "(door_open fridge)"} <= init
    assert "(item_at pie fridge)" not in init and "item_at" in rp.observed_predicates
    assert not any(f.startswith(("(on ", "(inside ")) for f in rp.dropped_facts), rp.dropped_facts
    steps = [s.text() for s in rp.steps]
    assert not any("pie" in s for s in steps) and "take_out(salmon, fridge)" in steps  # the pie is served
    assert "open_door(fridge)" not in steps

    # without the reset state there is no correspondence: item_at stays the model's, the facts are dropped
    rp = await replan_from_facts(rt, ws, facts, world="kitchen")
    assert "(item_at pie fridge)" in rp.kept_static and "(on pie table)" in rp.dropped_facts


async def test_a_model_whose_start_disagrees_with_the_world_gets_no_correspondence(rt, wm):
    # the model says the pie starts on the counter; the world's reset puts it in the fridge
    ws = await _workspace(rt, PROBLEM.replace("(item_at pie fridge)", "(item_at pie counter)"))
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False, use_llm=False, max_attempts=1,
                                                                max_replans=0), worlds=wm)
    pie = next(a for a in res.goal.atoms if a.goal == "(item_at pie kitchen_table)")
    assert pie.judged_by == "unverified" and pie.world_atom is None
    assert "no world predicate agrees" in pie.mapping and "inside|on: 1/3" in pie.mapping
    assert res.status != "success"


async def test_a_perturbation_during_execution_is_replanned_in_item_at(rt, wm):
    """The pie, once served, is put back into the fridge: the validator's retry re-plans from the
    facts, which read (inside pie fridge) back as (item_at pie fridge)."""
    ws = await _workspace(rt)
    moved = []

    async def perturb(rec):
        if not moved and rec.status == "done" and rec.step == "put_on_surface(pie, kitchen_table)":
            import anyio

            await anyio.to_thread.run_sync(lambda: _move_pie(wm, "table", "put_in", "fridge"))
            moved.append(rec.step)

    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="kitchen", seed=0,
                                                                storyboard=False, use_llm=False), worlds=wm,
                                                                after_step=perturb)
    assert moved and res.status == "success", res.message
    assert res.replans and res.replans[0].status == "solved", res.replans
    assert res.replans[0].trigger == "validator_retry"
    assert res.replans[0].steps == ["take_out(pie, fridge)", "put_on_surface(pie, kitchen_table)"]
    assert all(a.judged_by == "geometry" and a.holds for a in res.goal.atoms)


def test_the_inverse_map_is_all_members_of_the_union_or_none():
    from tapas_mcp.agents.execution import WorldView
    from tapas_mcp.ops.replan import _model_vocabulary, _read_model, _Reference, world_atom

    kinds = {"salmon": "item", "pie": "item", "fridge": "container", "microwave": "container", "table": "surface",
             "counter": "surface"}
    reset = [world_atom(f) for f in ("(closed fridge)", "(closed microwave)", "(inside salmon fridge)",
                                      "(inside pie fridge)", "(handempty)")]
    ref = _Reference(WorldView(world="kitchen", skills=[], kinds=kinds), reset)
    found: dict = {}
    vocab = _model_vocabulary(_read_model(DOMAIN, PROBLEM, 1 << 20), "kitchen", ref, found)
    assert vocab["inside"] == ["item_at"] and vocab["on"] == ["item_at"] and set(found) == {"item_at"}
    assert vocab["is-open"] == ["door_open"] and vocab["heated"] == ["is_heated"]  # names first, as before
    assert "item-at" in _model_vocabulary(_read_model(DOMAIN, PROBLEM, 1 << 20), "kitchen")  # no reference: names only
    # the model also has its own `inside`: item_at is not read through the union (its atoms stay the model's)
    both = DOMAIN.replace("(hand_free)", "(hand_free) (inside ?i - item ?c - container)", 1)
    found = {}
    vocab = _model_vocabulary(_read_model(both, PROBLEM, 1 << 20), "kitchen", ref, found)
    assert vocab["inside"] == ["inside"] and "on" not in vocab and vocab["item-at"] == ["item_at"] and not found
