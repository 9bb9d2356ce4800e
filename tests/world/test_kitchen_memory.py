"""The kitchen with the fridge memory: recalled for the paper's task, honoured by the executed plan,
and enforced by the world (a grab from the closed fridge fails with ``container_closed``).

No LLM: where an agent would apply the memory to the model, the test inserts the memory's
precondition itself when the memory is recalled (a stand-in for the Domain Generator, not a claim
about any model). Retrieval uses the real offline embeddings; execution the real pybullet kitchen.
"""

from __future__ import annotations

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.memory.store import MemoryStore
from tapas_mcp.ops import execution_ops, planning_ops
from tapas_mcp.ops.execution_ops import ExecutionRequest
from tapas_mcp.ops.replan import model_goal_atoms, world_atom
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.world import ERROR_CODES, PAPER_TASK_GOAL, PAPER_TASK_PLAN

pytestmark = pytest.mark.anyio

FRIDGE_MEMORY = "When taking items out of the fridge, the fridge must be opened before taking items out."
FRIDGE_RULE = "(is_open ?c)"  # the memory's details: the precondition it adds to grabbing from a container
PAPER_TASK = ("Put the pie on the kitchen table, and put the salmon on the table after heating it in the microwave. "
              "Both are in the fridge.")

DOMAIN = """
(define (domain kitchen-pie)
  (:requirements :adl)
  (:types item place - object container surface - place)
  (:predicates (near ?p - place) (is_open ?c - container) (closed ?c - container) (inside ?i - item ?c - container)
               (on ?i - item ?s - surface) (holding ?i - item) (handempty))
  (:action walk_to :parameters (?p - place) :precondition (not (near ?p))
    :effect (and (near ?p) (forall (?q - place) (when (near ?q) (not (near ?q))))))
  (:action open :parameters (?c - container) :precondition (and (near ?c) (closed ?c))
    :effect (and (is_open ?c) (not (closed ?c))))
  (:action grab :parameters (?i - item ?c - container)
    :precondition (and (near ?c) (inside ?i ?c) (handempty) MEMORY)
    :effect (and (holding ?i) (not (inside ?i ?c)) (not (handempty))))
  (:action put_on :parameters (?i - item ?s - surface) :precondition (and (holding ?i) (near ?s))
    :effect (and (on ?i ?s) (handempty) (not (holding ?i)))))
"""
PROBLEM = """
(define (problem pie) (:domain kitchen-pie)
  (:objects pie salmon - item fridge microwave - container table counter - surface)
  (:init (closed fridge) (closed microwave) (inside pie fridge) (inside salmon fridge) (handempty))
  (:goal (on pie table)))
"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="module")
def memory(home):
    store = MemoryStore(load_settings(env={}, home=str(home)))
    mid = store.store(FRIDGE_MEMORY, details=FRIDGE_RULE)
    store.store("For blocksworld towers, put the largest block at the bottom.")
    return store, mid


def test_fridge_memory_is_recalled_and_the_paper_task_honours_it(memory, wm):
    store, mid = memory
    hits = store.recall(PAPER_TASK, k=3)
    assert [h.entry.id for h in hits] == [mid] and hits[0].above_threshold  # the tower memory stays out
    assert store.recall("stack the red block on the blue block", k=3)[0].entry.id != mid

    state, _ = wm.reset("kitchen", "default", 0)
    assert {"(inside pie fridge)", "(inside salmon fridge)", "(closed fridge)"} <= set(state.facts)
    fridge_open = False
    taken_out = []
    for skill, args in PAPER_TASK_PLAN:
        res, _ = wm.execute("kitchen", skill, args)
        assert res.success, (skill, args, res.error, res.observation)
        if skill == "open" and args == ["fridge"]:
            fridge_open = True
        if skill == "close" and args == ["fridge"]:
            fridge_open = False
        if skill == "grab" and "(inside %s fridge)" % args[0] in res.removed:
            assert fridge_open, f"the plan took {args[0]} out of a closed fridge"  # the memory's rule
            taken_out.append(args[0])
    assert taken_out == ["pie", "salmon"]
    facts = {world_atom(f) for f in wm.facts("kitchen")}
    assert {world_atom(a) for a in PAPER_TASK_GOAL} <= facts  # pie and heated salmon on the table
    assert "(closed fridge)" in facts


def test_grab_from_the_closed_fridge_fails_with_a_clear_code(wm):
    wm.reset("kitchen", "default", 0)
    res, _ = wm.execute("kitchen", "walk_to", ["fridge"])
    assert res.success
    res, _ = wm.execute("kitchen", "grab", ["pie"])
    assert not res.success and res.error == "container_closed" and res.error in ERROR_CODES
    assert "fridge" in res.observation and res.hint
    assert {"(inside pie fridge)", "(handempty)", "(closed fridge)"} <= set(res.facts)  # nothing changed
    assert res.added == [] and res.removed == []


async def test_model_with_the_memory_executes_cleanly_and_without_it_the_world_objects(memory, rt, wm):
    store, mid = memory
    recalled = {h.entry.id: h.entry for h in store.recall(PAPER_TASK, k=3)}
    assert mid in recalled
    rule = recalled[mid].details
    outcomes = {}
    for label, extra in (("with_memory", rule), ("without_memory", "")):
        out = await planning_ops.solve(rt, domain_pddl=DOMAIN.replace("MEMORY", extra), problem_pddl=PROBLEM)
        assert out.result.status == "solved"
        plan = [s.action for s in out.result.plan]
        assert (plan.index("open") < plan.index("grab")) if label == "with_memory" else "open" not in plan
        res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="kitchen",
                                                                    scenario="default", seed=0), worlds=wm)
        goal = await model_goal_atoms(rt, out.workspace)
        assert set(goal.atoms) <= {world_atom(f) for f in res.final_facts}  # goal checked from the facts
        outcomes[label] = res
    good, bad = outcomes["with_memory"], outcomes["without_memory"]
    assert good.status == "success" and good.metrics.skills_failed == 0
    assert good.storyboard_path and good.storyboard_path.endswith("storyboard.png")
    # without the rule the plan grabs from the closed fridge: the world refuses with container_closed
    calls = [c for s in bad.steps for c in s.calls]
    failed = [c for c in calls if not c.success]
    assert failed and failed[0].skill == "grab" and failed[0].error == "container_closed"
    assert bad.metrics.skills_failed >= 1
