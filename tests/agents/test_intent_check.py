"""Issue 14, the plan-intent check in plan_task: the plan (as numbered instructions) and the final state
computed by simulating it in the model are checked against the user's text; a violated requirement
goes back to the Goal Generator and the task is solved again, bounded by the recursion limit.

The generators' and the checker's replies are scripted; the scripted checker judges only from the
final state it is *shown*, so what it decides depends on the simulation (never on a scripted fact)."""

from __future__ import annotations

import json
import re

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend
from tests.agents.conftest import Agents, ok, py
from tests.agents.test_memory_in_goal_generator import KITCHEN_DOMAIN, KITCHEN_INIT
from tapas_mcp.ops import llm as llm_ops

pytestmark = pytest.mark.anyio

TASK = ("A kitchen: containers that open and close, items taken out of them and put on the table.",
        "The pie is inside the closed fridge.",
        "Put the pie on the kitchen table. The fridge must be closed again at the end.")
GOAL_OPEN = "problem.add_goal(on_table(pie))\n"
GOAL_CLOSED = GOAL_OPEN + "problem.add_goal(Not(is_open(fridge)))\n"


def fridge_checker(seen: list[str]):
    """Flags the fridge when the simulated final state (the block it is shown) says it is open."""

    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        state = prompt.split("The final state after simulating the plan in the model:")[1].split("Side effects:")[0]
        if "is_open(fridge)" in state:
            return LLMResponse(text=json.dumps({"score": 0.3, "violated": ["the fridge must be closed at the end"],
                                                "feedback": "add the goal Not(is_open(fridge))"}))
        return LLMResponse(text=json.dumps({"score": 0.95, "violated": [], "feedback": "ok"}))

    return reply


def _agents(goals: list[str], seen: list[str], checker=fridge_checker) -> Agents:
    """The kitchen's scripted agents: the goal generator writes ``goals`` in turn, ``checker(seen)`` checks."""
    agents = Agents(domain_generator=[py(KITCHEN_DOMAIN)], initial_state_generator=[py(KITCHEN_INIT)],
                    goal_generator=[py(g) for g in goals], critic=[ok()] * (2 + len(goals)))
    agents.backends["intent_checker"] = ScriptedBackend(checker(seen))
    return agents


def _facts(prompt: str) -> set[str]:
    block = prompt.split("The final state after simulating the plan in the model:")[1].split("Side effects:")[0]
    return set(re.findall(r"^- (.+)$", block, re.M))


async def test_a_goal_missing_an_end_condition_is_flagged_revised_and_the_new_plan_satisfies_it(rt, attach):
    seen: list[str] = []
    agents = _agents([GOAL_OPEN, GOAL_CLOSED], seen)
    rt = attach(agents)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "solved", res.notes
    ic = res.intent_check
    assert (ic.verdict, ic.rounds, ic.revisions, ic.violated) == ("revised", 2, 1, [])
    assert ic.history[0].violated == ["the fridge must be closed at the end"]
    assert ic.history[0].goal_version == 1 and ic.history[1].goal_version == 2
    # the final states are the simulation's: open after the first plan, closed after the second
    assert _facts(seen[0]) == {"is_open(fridge)", "on_table(pie)"} == set(ic.history[0].final_state)
    assert _facts(seen[1]) == {"on_table(pie)"} == set(ic.history[1].final_state)
    # the checker saw the plan as numbered instructions and the text; the Goal Generator got the feedback
    assert re.search(r"^1\. open_c\(fridge\): .*open", seen[0], re.M | re.I) and "closed again at the end" in seen[0]
    revision = agents("goal_generator").requests[1].messages[-1].content
    assert "the fridge must be closed at the end" in revision and "Not(is_open(fridge))" in revision
    assert "close_c" in [s.action for s in res.solve.plan] and res.solve.validation.valid
    assert [o.stage for o in res.stages] == ["domain", "initial_state", "goal", "goal"]
    assert agents.remaining() == {}
    # every scripted call is counted: domain, init, goal x2, critic x4, checker x2
    assert res.llm_usage.calls == agents.total_calls() == 10


async def test_a_correct_formulation_passes_without_a_revision(rt, attach):
    seen: list[str] = []
    agents = _agents([GOAL_CLOSED], seen)
    rt = attach(agents)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "solved"
    assert (res.intent_check.verdict, res.intent_check.rounds, res.intent_check.revisions) == ("satisfied", 1, 0)
    assert agents.calls("goal_generator") == 1 and agents.calls("intent_checker") == 1
    assert res.llm_usage.calls == agents.total_calls() == 7

    agents = _agents([GOAL_CLOSED], seen)
    res_off = await llm_ops.plan_task(attach(agents, intent_check=False), *TASK)
    assert res_off.status == "solved" and res_off.intent_check is None and agents.calls("intent_checker") == 0
    # the check costs exactly one call (the checker's)
    assert res_off.llm_usage.calls == agents.total_calls() == res.llm_usage.calls - 1


async def test_the_loop_stops_at_the_recursion_limit_with_a_clear_verdict(rt, attach):
    seen: list[str] = []
    agents = _agents([GOAL_OPEN, GOAL_OPEN], seen)  # the Goal Generator never adds the condition
    rt = attach(agents, recursion_limit=1)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "solved"  # the plan is valid for the model; the check says it is not what was meant
    ic = res.intent_check
    assert (ic.verdict, ic.rounds, ic.revisions) == ("violated", 2, 1)
    assert ic.violated == ["the fridge must be closed at the end"]
    assert "recursion limit 1" in ic.note and any("intent check" in n for n in res.notes)
    assert agents.calls("goal_generator") == 2 and agents.remaining() == {}
    assert res.llm_usage.calls == agents.total_calls() == 10


async def test_an_unreadable_checker_reply_never_passes(rt, attach):
    agents = _agents([GOAL_CLOSED], [])
    agents.backends["intent_checker"] = ScriptedBackend(["the plan looks fine to me", "still no JSON"])
    res = await llm_ops.plan_task(attach(agents, recursion_limit=0), *TASK)
    assert res.intent_check.verdict == "violated" and res.intent_check.rounds == 1


async def test_the_final_state_is_the_simulators_and_an_inapplicable_step_stops_it(rt):
    from tapas_mcp.agents.prompts import system_prompt
    from tapas_mcp.planning import api
    from tapas_mcp.results import PlanStep

    domain = """(define (domain k) (:requirements :strips :typing) (:types item box)
      (:predicates (open ?b - box) (in ?i - item ?b - box) (out ?i - item))
      (:action open :parameters (?b - box) :precondition (not (open ?b)) :effect (open ?b))
      (:action take :parameters (?i - item ?b - box) :precondition (and (open ?b) (in ?i ?b))
        :effect (and (not (in ?i ?b)) (out ?i))))"""
    problem = """(define (problem p) (:domain k) (:objects pie - item fridge - box)
      (:init (in pie fridge)) (:goal (out pie)))"""
    plan = [PlanStep(index=0, action="open", args=["fridge"]), PlanStep(index=1, action="take", args=["pie", "fridge"])]
    done = await api.simulate_plan(rt.pool, rt.settings, domain, problem, plan)
    assert set(done["facts"]) == {"open(fridge)", "out(pie)"} and done["applied"] == 2 and not done["step_error"]
    # the trajectory: the initial facts and what each step added and deleted
    assert done["initial"] == ["in(pie, fridge)"] and not done["truncated"]
    assert done["steps"] == [
        {"index": 0, "action": "open", "args": ["fridge"], "added": ["open(fridge)"], "deleted": []},
        {"index": 1, "action": "take", "args": ["pie", "fridge"], "added": ["out(pie)"], "deleted": ["in(pie, fridge)"]}]
    stuck = await api.simulate_plan(rt.pool, rt.settings, domain, problem, plan[1:])
    assert stuck["facts"] == ["in(pie, fridge)"] and stuck["applied"] == 0 and "not applicable" in stuck["step_error"]
    assert stuck["steps"] == []
    # the policies are data: `always` keeps the old never-assume rule, `never` has no ask_user
    assert "NEVER assume" in system_prompt("initial_state_generator", ask="always")
    assert "`ask_user` is unavailable" in system_prompt("initial_state_generator", ask="never")


async def test_a_revision_that_asks_the_user_resumes_without_repeating_the_check(rt, attach):
    """During the revision the Goal Generator requests an object and the Initial State Generator asks
    the user: the answer continues that revision; the checker call that found the violation is not
    made again (2 checker calls in all; re-running the solve step would make 3)."""
    from tapas_mcp.llm import tool_reply

    seen: list[str] = []
    request = tool_reply("missing_objects", object_type="Container", object_description="the freezer beside the fridge")
    ask = tool_reply("ask_user", questions=[{"id": "freezer_open", "question": "Is the freezer open at the start?",
                                              "type": "string"}], why="the freezer's door is not described")
    freezer = KITCHEN_INIT + 'freezer = Object("freezer", Container)\nproblem.add_object(freezer)\n'
    agents = Agents(domain_generator=[py(KITCHEN_DOMAIN)], initial_state_generator=[py(KITCHEN_INIT), ask, py(freezer)],
                    goal_generator=[py(GOAL_OPEN), request, py(GOAL_CLOSED)], critic=[ok()] * 8)
    agents.backends["intent_checker"] = ScriptedBackend(fridge_checker(seen))
    rt = attach(agents)
    first = await llm_ops.plan_task(rt, *TASK)
    assert first.status == "needs_input" and [q.id for q in first.questions] == ["freezer_open"], first.notes
    assert agents.calls("intent_checker") == 1 and agents.calls("goal_generator") == 2
    res = await llm_ops.plan_task(rt, None, None, None, workspace=first.workspace, answers={"freezer_open": "closed"})
    assert res.status == "solved", res.notes
    assert agents.calls("intent_checker") == 2 and agents.calls("goal_generator") == 3
    assert agents.calls("initial_state_generator") == 3
    ic = res.intent_check
    assert (ic.verdict, ic.rounds, ic.revisions) == ("revised", 2, 1)
    assert ic.history[0].violated == ["the fridge must be closed at the end"] and ic.history[1].goal_version == 2
    assert "close_c" in [s.action for s in res.solve.plan] and res.solve.validation.valid
    assert [(a.tool, a.requester, a.decision) for a in res.adaptations] == [
        ("missing_objects", "goal_generator", "applied")]
    # the continued conversation is the revision's: it still holds the checker's feedback
    msgs = agents("goal_generator").requests[-1].messages
    assert "the fridge must be closed at the end" in msgs[1].content and "freezer" in msgs[-1].content
    assert rt.store.current_versions(first.workspace) == {"domain": 1, "initial_state": 2, "goal": 2}
    assert llm_ops.load_memory(rt, first.workspace).pending is None


async def test_check_plan_intent_checks_a_plan_solved_elsewhere_and_respects_the_option(rt, attach):
    from tapas_mcp.ops import planning_ops

    seen: list[str] = []
    agents = _agents([GOAL_OPEN, GOAL_CLOSED], seen)
    rt = attach(agents, intent_check=False)
    ws = None
    for st, text in zip(("domain", "initial_state", "goal"), TASK):
        r = await llm_ops.generate_stage(rt, st, text, workspace=ws)
        ws = r.workspace
    solved = await planning_ops.solve(rt, workspace=ws)
    off = await llm_ops.check_plan_intent(rt, ws, solved=solved)
    assert off.status == "off" and off.intent_check is None and off.solved is solved
    assert agents.calls("intent_checker") == 0 and off.llm_usage.calls == 0
    on = await llm_ops.check_plan_intent(attach(agents), ws, solved=solved)
    assert on.status == "checked" and on.intent_check.verdict == "revised" and on.intent_check.revisions == 1
    assert "close_c" in [s.action for s in on.solved.result.plan] and on.solved.plan_id != solved.plan_id
    assert [o.stage for o in on.stages] == ["goal"] and on.llm_usage.calls == 4  # check, goal + critic, check
    assert agents.calls("intent_checker") == 2 and agents.remaining() == {}


async def test_plan_task_measures_what_the_check_cost(rt, attach):
    """Not published (tools/list stays small): the usage of the check's calls, for the benchmarks."""
    agents = _agents([GOAL_OPEN, GOAL_CLOSED], [])
    res = await llm_ops.plan_task(attach(agents), *TASK)
    u = res.intent_usage
    assert res.intent_check.verdict == "revised"
    assert u.calls == 4 and set(u.agents) == {"intent_checker", "goal_generator", "critic"}  # check, revise, check
    assert u.agents["intent_checker"].calls == 2 and res.llm_usage.calls == u.calls + 6
    assert "intent_usage" not in res.model_dump() and "_intent_usage" not in type(res).model_json_schema()["properties"]
    off = await llm_ops.plan_task(attach(_agents([GOAL_CLOSED], []), intent_check=False), *TASK)
    assert off.intent_usage is None
