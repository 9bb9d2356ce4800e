"""Issue 22, the sharper plan-intent check: the checker sees the simulated trajectory (each step with
what it added and deleted) and the side effects (what the plan changes that no goal condition
mentions); a flawed step it names reaches the Goal Generator and rides on the change request the Goal
Generator makes, with the simulated changes of that step; a side effect it finds unsettled is put
to the user by the Goal Generator and the answer reaches the next round.

The checkers are scripted functions that decide only from the input they are shown (the mechanics:
what the checker sees and where its verdict goes; never that a model finds the flaw)."""

from __future__ import annotations

import json
import re

import pytest

from tapas_mcp.agents.intent import (
    MAX_DETAILED_STEPS,
    MAX_PLAN_LINES,
    FlawedStep,
    SimStep,
    Simulation,
    _attach,
    plan_text,
    side_effects,
)
from tapas_mcp.agents.translator import Instruction
from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend, tool_reply
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.agents.test_intent_check import GOAL_CLOSED, GOAL_OPEN, _agents

pytestmark = pytest.mark.anyio

OK = json.dumps({"score": 0.95, "violated": [], "feedback": "ok"})


def _section(prompt: str, head: str, end: str) -> str:
    return prompt.split(head)[1].split(end)[0]


def _side_effects(prompt: str) -> list[str]:
    block = _section(prompt, "Side effects: what the plan changes that no goal condition mentions", "The model's goal")
    return re.findall(r"^- (.+)$", block, re.M)


# ------------------------------------------------------------------------------------ side effects

KITCHEN = ("A kitchen: containers that open and close, items taken out of them and put on the table.",
           "The pie is inside the closed fridge.",
           "Put the pie on the kitchen table.")  # nothing about the fridge: the text does not settle it
QID = "allow_is_open_fridge"


def door_checker(seen: list[str]):
    """Unsettled while the fridge is left open and nobody has said whether that may be; passes once
    the side effect is gone."""

    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        if "is_open(fridge): false -> true" in _side_effects(prompt) and QID not in prompt:
            return LLMResponse(text=json.dumps({
                "score": 0.5, "violated": [], "feedback": "the text does not say whether the fridge may stay open",
                "unsettled": [{"effect": "is_open(fridge)", "question": "May the fridge stay open at the end?"}]}))
        return LLMResponse(text=OK)

    return reply


def _kitchen_agents(goals: list[str], seen: list[str]) -> Agents:
    return _agents(goals, seen, door_checker)


async def test_an_unsettled_side_effect_is_asked_and_the_answer_reaches_the_next_round(rt, attach):
    seen: list[str] = []
    agents = _kitchen_agents([GOAL_OPEN, GOAL_CLOSED], seen)
    rt = attach(agents)
    first = await llm_ops.plan_task(rt, *KITCHEN)
    # what the plan changed that the goal does not mention; the goal's own atom is not a side effect
    assert _side_effects(seen[0]) == ["is_open(fridge): false -> true", "inside(pie, fridge): true -> false"]
    # the unsettled verdict is a question to the user (the Goal Generator's ask mechanism), not a guess
    assert first.status == "needs_input", first.notes
    assert [(q.id, q.question) for q in first.questions] == [(QID, "May the fridge stay open at the end?")]
    assert agents.calls("goal_generator") == 1 and agents.calls("intent_checker") == 1
    pending = llm_ops.load_memory(rt, first.workspace).pending
    assert (pending.agent, pending.stage) == ("goal_generator", "goal")

    res = await llm_ops.plan_task(rt, None, None, None, workspace=first.workspace,
                                  answers={QID: "No, close it again at the end."})
    assert res.status == "solved", res.notes
    revision = agents("goal_generator").requests[1].messages[-1].content
    assert "May the fridge stay open at the end? -> 'No, close it again at the end.'" in revision
    assert "- is_open(fridge)" in revision  # the side effect the answer is about
    # the next round's checker sees the question and the answer, and the side effect is gone
    assert f"- May the fridge stay open at the end? -> 'No, close it again at the end.'  (answer id `{QID}`)" \
        in seen[1]
    assert "is_open(fridge): false -> true" not in _side_effects(seen[1])
    ic = res.intent_check
    assert (ic.verdict, ic.rounds, ic.revisions) == ("revised", 2, 1)
    assert ic.history[0].unsettled == ["is_open(fridge)"] and ic.history[1].unsettled == []
    assert "close_c" in [s.action for s in res.solve.plan]
    assert (agents.calls("goal_generator"), agents.calls("intent_checker")) == (2, 2) and agents.remaining() == {}


async def test_a_client_that_can_elicit_is_asked_within_the_same_call(rt, attach):
    asked: list[tuple[str, str]] = []

    async def elicit(message, questions):
        asked.extend((q.id, message) for q in questions)
        return {q.id: "yes, it may stay open" for q in questions}

    seen: list[str] = []
    agents = _kitchen_agents([GOAL_OPEN, GOAL_OPEN], seen)
    res = await llm_ops.plan_task(attach(agents), *KITCHEN, elicit=elicit)
    assert res.status == "solved" and not res.questions, res.notes
    assert [a[0] for a in asked] == [QID] and "does not say whether that is allowed" in asked[0][1]
    assert "May the fridge stay open at the end? -> 'yes, it may stay open'" in seen[1]
    assert (res.intent_check.verdict, res.intent_check.rounds) == ("revised", 2) and agents.remaining() == {}


async def test_with_policy_never_the_goal_generator_is_told_to_choose_and_record(rt, attach):
    seen: list[str] = []
    agents = _kitchen_agents([GOAL_OPEN, GOAL_CLOSED], seen)
    agents.backends["intent_checker"] = ScriptedBackend([
        json.dumps({"score": 0.5, "violated": [], "unsettled": ["is_open(fridge)"], "feedback": "unsettled"}), OK])
    res = await llm_ops.plan_task(attach(agents, ask="never"), *KITCHEN)
    assert res.status == "solved" and not res.questions, res.notes
    revision = agents("goal_generator").requests[1].messages[-1].content
    assert "nobody can be asked" in revision and "record_assumption" in revision and "- is_open(fridge)" in revision


# ------------------------------------------------------------------------------------ a flawed step

GLASS_NL = ("Glasses hold drinks. A glass is filled with a drink only when it is clean and empty; pouring a drink "
            "out leaves the glass empty; washing an empty glass makes it clean, and a washed glass no longer "
            "counts as used for any drink.")
GLASS_DOMAIN = '''from unified_planning.shortcuts import *

Glass = UserType("Glass")
Drink = UserType("Drink")
clean = Fluent("clean", BoolType(), g=Glass)
empty = Fluent("empty", BoolType(), g=Glass)
holds = Fluent("holds", BoolType(), g=Glass, d=Drink)
used = Fluent("used", BoolType(), g=Glass, d=Drink)

fill = InstantaneousAction("fill", g=Glass, d=Drink)
g, d = fill.parameter("g"), fill.parameter("d")
fill.add_precondition(empty(g))
fill.add_precondition(clean(g))
fill.add_effect(empty(g), False)
fill.add_effect(clean(g), False)
fill.add_effect(holds(g, d), True)
fill.add_effect(used(g, d), True)
pour = InstantaneousAction("pour", g=Glass, d=Drink)
g, d = pour.parameter("g"), pour.parameter("d")
pour.add_precondition(holds(g, d))
pour.add_effect(holds(g, d), False)
pour.add_effect(empty(g), True)
WASH

problem = Problem("glasses")
for f in (clean, empty, holds, used):
    problem.add_fluent(f, default_initial_value=False)
problem.add_actions([fill, pour, wash])
'''
FLAWED = GLASS_DOMAIN.replace("WASH", '''wash = InstantaneousAction("wash", g=Glass)
wash.add_precondition(empty(wash.parameter("g")))
wash.add_effect(clean(wash.parameter("g")), True)''')  # keeps used(g, d): the planted flaw
FIXED = GLASS_DOMAIN.replace("WASH", '''wash = InstantaneousAction("wash", g=Glass, d=Drink)
g, d = wash.parameter("g"), wash.parameter("d")
wash.add_precondition(empty(g))
wash.add_precondition(used(g, d))
wash.add_effect(clean(g), True)
wash.add_effect(used(g, d), False)''')
GLASS_INIT = '''g1 = Object("g1", Glass)
gin = Object("gin", Drink)
tonic = Object("tonic", Drink)
problem.add_objects([g1, gin, tonic])
problem.set_initial_value(holds(g1, gin), True)
problem.set_initial_value(used(g1, gin), True)
'''
GLASS_GOAL = "problem.add_goal(holds(g1, tonic))\n"
GLASS = (GLASS_NL, "Glass g1 holds gin. There is also tonic.", "Glass g1 must hold tonic.")


def wash_checker(seen: list[str]):
    """Flags the wash step (by the number it is shown under) when its simulated changes keep `used`."""

    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        m = re.search(r"^(\d+)\. wash\(.*\n   (.*)$", prompt, re.M)
        if m and "deletes used(" not in m.group(2):
            return LLMResponse(text=json.dumps({
                "score": 0.3, "violated": [], "feedback": "wash must delete used",
                "steps": [{"step": int(m.group(1)), "action": "wash",
                           "why": "a washed glass no longer counts as used, but the step keeps used"}]}))
        return LLMResponse(text=OK)

    return reply


async def test_a_flawed_step_is_named_and_the_change_request_carries_it(rt, attach):
    seen: list[str] = []
    request = tool_reply("action_modification", action_name="wash",
                         change_description="washing must also delete used(g, d)")
    agents = Agents(domain_generator=[py(FLAWED), py(FIXED)], initial_state_generator=[py(GLASS_INIT)] * 2,
                    goal_generator=[py(GLASS_GOAL), request, py(GLASS_GOAL)], critic=[ok()] * 6)
    agents.backends["intent_checker"] = ScriptedBackend(wash_checker(seen))
    res = await llm_ops.plan_task(attach(agents), *GLASS)
    assert res.status == "solved", res.notes
    # the checker saw every step with its simulated changes
    plan = _section(seen[0], "with what each step adds and deletes in the model (simulated):", "The final state")
    lines = plan.strip().splitlines()
    assert [x.split(": ")[0] for x in lines[::2]] == ["1. pour(g1, gin)", "2. wash(g1)", "3. fill(g1, tonic)"]
    assert lines[1::2] == ["   adds empty(g1); deletes holds(g1, gin)", "   adds clean(g1)",
                           "   adds holds(g1, tonic), used(g1, tonic); deletes clean(g1), empty(g1)"]
    step = ("step 2 wash(g1): a washed glass no longer counts as used, but the step keeps used "
            "[simulated: adds clean(g1)]")
    ic = res.intent_check
    assert ic.history[0].steps == [step] and (ic.verdict, ic.revisions) == ("revised", 1)
    # the Goal Generator's instruction names the step; its request carries it to the Domain Generator
    assert step in agents("goal_generator").requests[1].messages[-1].content
    (rec,) = res.adaptations
    assert (rec.tool, rec.requester, rec.decision) == ("action_modification", "goal_generator", "applied")
    assert rec.arguments["change_description"] == ("washing must also delete used(g, d)\n[the intent check (round 1) "
                                                   f"that led to this request: {step}]")
    assert step in agents("domain_generator").requests[1].messages[-1].content
    # after the fix the step deletes `used`, and the second check passes
    assert re.search(r"^2\. wash\(g1, gin\): .*\n   adds clean\(g1\); deletes used\(g1, gin\)$", seen[1], re.M)
    assert [o.stage for o in res.stages] == ["domain", "initial_state", "goal", "domain", "initial_state", "goal"]
    assert agents.remaining() == {}


def test_a_step_is_named_by_the_simulation_and_long_plans_keep_every_action_once():
    odd = {149: "wash", 230: "drop"}  # actions first used after the detailed part and after the listed lines
    sim = Simulation(steps=[SimStep(index=i, action=odd.get(i, "move"), args=[f"p{i}"],
                                    added=[f"at(p{i})"], deleted=[f"h(p{i}) = 0", f"at(p{i - 1})"] if i else [])
                            for i in range(250)])
    sim.steps[3].added.append("h(p3) = 1")
    assert sim.steps[3].changes() == "adds at(p3); deletes at(p2); sets h(p3) 0 -> 1"
    # a wrong number with the right action is moved to that action's step; a step the plan lacks is kept
    named = _attach([FlawedStep(step=7, action="wash", why="x"), FlawedStep(step=999, action="fly")], sim)
    assert (named[0].step, named[0].action, named[0].changes) == (150, "wash(p149)", sim.steps[149].changes())
    assert (named[1].step, named[1].action, named[1].changes) == (999, "fly", "")
    text = plan_text([Instruction(index=i, action=s.action, text=f"do {i}.") for i, s in enumerate(sim.steps)], sim)
    lines = text.splitlines()
    assert "150. wash(p149): do 149." in lines and lines[lines.index("150. wash(p149): do 149.") + 1].startswith("   adds")
    assert f"{MAX_DETAILED_STEPS + 1}. move(p{MAX_DETAILED_STEPS}): do {MAX_DETAILED_STEPS}." in lines
    assert lines[lines.index(f"{MAX_DETAILED_STEPS + 1}. move(p{MAX_DETAILED_STEPS}): do {MAX_DETAILED_STEPS}.") + 1
                 ].startswith(f"{MAX_DETAILED_STEPS + 2}.")  # no changes after the detailed part
    assert f"{MAX_PLAN_LINES + 1}. move" not in text
    drop = lines.index("231. drop(p230): do 230.")
    assert lines[drop - 1:drop + 3] == ["   ... (30 step(s) not shown)", "231. drop(p230): do 230.",
                                        "   " + sim.steps[230].changes(), "   ... (19 step(s) not shown)"]
    assert "the plan has 250 steps" in lines[-1] and f"after step {MAX_PLAN_LINES} only those" in lines[-1]
    assert len([x for x in lines if re.match(r"\d+\. ", x)]) == MAX_PLAN_LINES + 1


def test_side_effects_leave_out_what_a_goal_mentions_also_under_a_quantifier():
    sim = Simulation(initial=["on(b1, b2)", "h(p1) = 0", "clear(b3)"],
                     final=["on(b3, b1)", "h(p1) = 2", "clear(b3)", "held(b1)"])
    assert side_effects(sim, ["on(b3, b1)"]) == ["h(p1): 0 -> 2", "held(b1): false -> true",
                                                 "on(b1, b2): true -> false"]
    assert side_effects(sim, ["Forall (Block b) (not held(b))", "(1 <= h(p1))"]) == [
        "on(b3, b1): false -> true", "on(b1, b2): true -> false"]
