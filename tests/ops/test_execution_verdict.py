"""execute_plan is no success when nothing ran (issue 13): a plan whose every step is
unmappable_step (no skill performs it) and whose goal the world cannot check is `critical`, not
`success`; no re-planning to the same plan. Real planner, real tabletop world, deterministic mapper."""

from __future__ import annotations

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.ops import execution_ops, planning_ops
from tapas_mcp.ops.execution_ops import ExecutionRequest
from tapas_mcp.ops.runtime import Runtime

pytestmark = pytest.mark.anyio

# actions no skill performs, a goal predicate the world has no geometry for
MAGIC_DOMAIN = """(define (domain magic) (:requirements :strips :typing) (:types block)
 (:predicates (glowing ?x - block) (charged ?x - block))
 (:action charge :parameters (?x - block) :precondition (and) :effect (charged ?x))
 (:action enchant :parameters (?x - block) :precondition (charged ?x) :effect (glowing ?x)))"""
MAGIC_PROBLEM = """(define (problem p) (:domain magic) (:objects red_block - block)
 (:init) (:goal (glowing red_block)))"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def test_no_skill_ran_is_not_success_and_no_identical_replan(rt, wm):
    out = await planning_ops.solve(rt, domain_pddl=MAGIC_DOMAIN, problem_pddl=MAGIC_PROBLEM)
    assert out.result.status == "solved" and out.result.length == 2
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="tabletop",
                                                                scenario="sizes", seed=0, use_llm=False,
                                                                storyboard=True), worlds=wm)
    assert res.metrics.skills_run == 0
    assert [s.error for s in res.steps] == ["unmappable_step"]  # stopped at the first: nothing else can run
    assert res.verdict.verdict == "critical" and res.status == "critical", res.message
    assert "no skill ran" in res.verdict.feedback and "unmappable_step" in res.verdict.feedback
    assert res.replans == []  # re-planning from the same facts would give the same plan
    assert any("no re-planning" in w for w in res.warnings)
    assert "critical" in res.message and "success" not in res.message
    assert res.storyboard_path  # its last caption is "end: critical", not "end: success"


def test_same_plan_and_nothing_ran_helpers():
    from tapas_mcp.agents.validator import GoalCheck, Verdict

    class Ins:
        def __init__(self, action, args):
            self.action, self.args = action, args

    assert execution_ops._same_plan([Ins("a", ["x"])], [Ins("a", ["x"])])
    assert not execution_ops._same_plan([Ins("a", ["x"])], [Ins("a", ["y"])])
    ok = Verdict(verdict="success", unverified=["glowing(red_block)"])
    check = GoalCheck(satisfied=True, unverified=["glowing(red_block)"])
    assert execution_ops._nothing_ran(ok, check, [], 0, "tabletop").verdict == "success"  # empty plan: fine
    full = GoalCheck(satisfied=True)
    from tapas_mcp.agents.execution import StepRecord

    failed = StepRecord.model_validate({"index": 0, "step": "charge(red_block)", "instruction": "charge",
                                        "status": "failed", "error": "unmappable_step"})
    assert execution_ops._nothing_ran(ok, full, [failed], 0, "tabletop").verdict == "success"  # facts confirm
    assert execution_ops._nothing_ran(ok, check, [failed], 0, "tabletop").verdict == "critical"
    assert execution_ops._nothing_ran(ok, check, [failed], 3, "tabletop").verdict == "success"  # skills ran


# the world's predicates (so re-planning from its facts works) but an action no skill performs
LEVITATE_DOMAIN = """(define (domain levitate) (:requirements :strips :typing) (:types block)
 (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block))
 (:action frobnicate :parameters (?x - block ?y - block)
   :precondition (and (clear ?x) (clear ?y) (ontable ?x)) :effect (and (on ?x ?y) (not (ontable ?x)) (not (clear ?y)))))"""
LEVITATE_PROBLEM = """(define (problem p) (:domain levitate) (:objects red_block green_block blue_block - block)
 (:init (ontable red_block) (ontable green_block) (ontable blue_block)
        (clear red_block) (clear green_block) (clear blue_block))
 (:goal (and (on green_block blue_block))))"""


async def test_an_unmappable_action_is_not_replanned_to_the_same_plan(rt, wm):
    out = await planning_ops.solve(rt, domain_pddl=LEVITATE_DOMAIN, problem_pddl=LEVITATE_PROBLEM)
    assert out.result.status == "solved"
    res = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=out.workspace, world="tabletop",
                                                                scenario="sizes", seed=0, use_llm=False,
                                                                storyboard=False, max_replans=2), worlds=wm)
    assert res.metrics.skills_run == 0 and [s.error for s in res.steps] == ["unmappable_step"]
    assert res.replans == [], [(r.trigger, r.steps) for r in res.replans]
    assert res.status == "critical" and res.verdict.verdict == "critical"
    assert "frobnicate" in res.verdict.feedback and "unmappable_step" in res.verdict.feedback


def test_a_critical_end_gets_the_red_band():
    from tapas_mcp.ops.storyboard import _is_failure

    assert _is_failure("end: critical") and _is_failure("2. FAILED pick(a)") and not _is_failure("end: success")
