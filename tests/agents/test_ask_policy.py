"""Issue 14, the ask policy: ask only for facts with no default that change the plan, list every
assumption, and with ``never`` choose and record instead of asking. The generators' replies are
scripted (the mechanics: which tools are offered, what the prompt says, what the result lists)."""

from __future__ import annotations

import pytest

from tapas_mcp.config import AgentSettings, load_settings
from tapas_mcp.errors import ConfigError
from tapas_mcp.llm import tool_reply
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.ops.authoring import submit_stage
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

ROBOT_DOMAIN = '''from unified_planning.shortcuts import *

Robot = UserType("Robot")
Room = UserType("Room")
Color = UserType("Color")
at = Fluent("at", BoolType(), r=Robot, x=Room)
painted = Fluent("painted", BoolType(), r=Robot, c=Color)

move = InstantaneousAction("move", r=Robot, a=Room, b=Room)
r, a, b = move.parameter("r"), move.parameter("a"), move.parameter("b")
move.add_precondition(at(r, a))
move.add_effect(at(r, a), False)
move.add_effect(at(r, b), True)
repaint = InstantaneousAction("repaint", r=Robot, old=Color, new=Color)
r, old, new = repaint.parameter("r"), repaint.parameter("old"), repaint.parameter("new")
repaint.add_precondition(painted(r, old))
repaint.add_effect(painted(r, old), False)
repaint.add_effect(painted(r, new), True)

problem = Problem("robots")
for f in (at, painted):
    problem.add_fluent(f, default_initial_value=False)
problem.add_actions([move, repaint])
'''
ROBOT_INIT = '''r1 = Object("r1", Robot)
k1 = Object("k1", Room)
k2 = Object("k2", Room)
red = Object("red", Color)
blue = Object("blue", Color)
problem.add_objects([r1, k1, k2, red, blue])
problem.set_initial_value(at(r1, k1), True)
problem.set_initial_value(painted(r1, {colour}), True)
'''
ROBOT_GOAL = "problem.add_goal(at(r1, k2))\nproblem.add_goal(painted(r1, blue))\n"
TASK = ("Robots move between rooms and can be repainted.",
        "Robot r1 is in room k1; there are rooms k1 and k2 and the colours red and blue.",
        "Robot r1 must be blue and in room k2.")
COLOUR_Q = [{"id": "colour_r1", "question": "What colour is robot r1 at the start?", "type": "string"}]


def _system(agents: Agents, agent: str, i: int = 0) -> str:
    return agents(agent).requests[i].messages[0].content


async def test_a_colour_the_text_never_gives_is_asked_once_with_policy_needed(rt, attach):
    agents = Agents(domain_generator=[py(ROBOT_DOMAIN)], critic=[ok()] * 3,
                    initial_state_generator=[tool_reply("ask_user", questions=COLOUR_Q, why="the colour is not given"),
                                             py(ROBOT_INIT.format(colour="red"))],
                    goal_generator=[py(ROBOT_GOAL)],
                    intent_checker=['{"score": 0.95, "violated": [], "feedback": "ok"}'])
    rt = attach(agents)
    first = await llm_ops.plan_task(rt, *TASK)
    assert first.status == "needs_input" and [q.id for q in first.questions] == ["colour_r1"]
    isg = agents("initial_state_generator").requests[0]
    assert "ask_user" in {t.name for t in isg.tools} and "record_assumption" in {t.name for t in isg.tools}
    assert "policy: ask only what is needed" in _system(agents, "initial_state_generator")
    assert "Closed world" in _system(agents, "initial_state_generator")

    done = await llm_ops.plan_task(rt, None, None, None, workspace=first.workspace, answers={"colour_r1": "red"})
    assert done.status == "solved", done.notes
    asked = [c.name for rq in agents("initial_state_generator").requests for m in rq.messages for c in m.tool_calls]
    assert asked.count("ask_user") == 1 and not done.questions  # asked once, answered, not asked again
    assert [s.action for s in done.solve.plan] == ["move", "repaint"] or [s.action for s in done.solve.plan] == [
        "repaint", "move"]
    assert done.intent_check.verdict == "satisfied"
    # the colour is the user's fact, not an assumption; the closed-world defaults are listed
    assert not [a for o in done.stages for a in o.assumptions if a.kind == "chosen"]
    assert {a.what.split()[0] for o in done.stages for a in o.assumptions if a.kind == "closed_world"} == {"at", "painted"}
    assert agents.remaining() == {}


async def test_policy_never_offers_no_ask_user_and_records_the_choice(rt, attach):
    agents = Agents(domain_generator=[py(ROBOT_DOMAIN)], critic=[ok()] * 3,
                    initial_state_generator=[
                        tool_reply("ask_user", questions=COLOUR_Q),  # a model ignoring the policy is refused
                        tool_reply("record_assumption", what="robot r1 starts red (the text gives no colour)",
                                   objects=["r1"]),
                        py(ROBOT_INIT.format(colour="red"))],
                    goal_generator=[py(ROBOT_GOAL)])
    rt = attach(agents, ask="never", intent_check=False)
    res = await llm_ops.plan_task(rt, *TASK)
    assert res.status == "solved" and not res.questions and res.resume is None
    isg = agents("initial_state_generator").requests
    assert "ask_user" not in {t.name for t in isg[0].tools}
    assert "policy: never ask" in _system(agents, "initial_state_generator")
    refused = isg[1].messages[-1]
    assert refused.is_error and "ask_user is unavailable" in refused.content
    chosen = [a for o in res.stages for a in o.assumptions if a.kind == "chosen"]
    assert [(a.what, a.objects, a.part, a.agent) for a in chosen] == [
        ("robot r1 starts red (the text gives no colour)", ["r1"], "initial_state", "initial_state_generator")]
    assert res.intent_check is None  # TAPAS_AGENT_INTENT_CHECK=0
    assert agents.remaining() == {}


async def test_unstated_boolean_facts_ask_nothing_and_list_closed_world_assumptions(rt, attach):
    agents = Agents(initial_state_generator=[py(BLOCKSWORLD_INIT)], critic=[ok()])
    rt = attach(agents)
    ws = (await submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    res = await llm_ops.generate_stage(rt, "initial_state", "Three blocks: b2 on b1; b1 and b3 on the table; "
                                                            "b2 and b3 are clear; the hand is empty.", workspace=ws)
    assert res.accepted and res.status == "accepted" and not res.questions
    assert agents.calls("initial_state_generator") == 1
    cw = {a.what.split()[0]: a for a in res.stages[-1].assumptions if a.kind == "closed_world"}
    assert set(cw) == {"on", "ontable", "clear", "holding", "handempty"}
    assert "holds for none initially" in cw["holding"].what  # nobody said a block is held: none is
    assert "set true for 1" in cw["on"].what and cw["on"].part == "initial_state"


def test_ask_policy_and_intent_check_settings(tmp_path):
    def agent(env):
        return load_settings(env=env, home=str(tmp_path)).agent

    opts = agent({"TAPAS_AGENT_ASK": "never", "TAPAS_AGENT_INTENT_CHECK": "0"})
    assert (opts.ask, opts.intent_check) == ("never", False) and opts.intent_check is False
    assert (agent({}).ask, agent({}).intent_check) == ("needed", True)
    assert agent({"TAPAS_AGENT_INTENT_CHECK": "off"}).intent_check is False
    for bad in ({"TAPAS_AGENT_ASK": "sometimes"}, {"TAPAS_AGENT_INTENT_CHECK": "2"}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            agent(bad)
    # built directly (tests, benchmarks) the options get the same checks
    for bad in ({"ask": "sometimes"}, {"tau": 1.5}, {"max_iterations": 0}, {"recursion_limit": -1}, {"max_tokens": 0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            AgentSettings(**bad)
