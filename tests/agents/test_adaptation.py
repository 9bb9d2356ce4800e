"""Tool-mediated adaptation (paper §III-A, Figure 1 and the domain-diff figure), scripted LLM.

The scripted replies decide what each agent 'says'; the tests check what the system does with it:
tool calls routed upstream, new versions with reason and diff, downstream regeneration, questions
instead of assumptions, rejection of false positives, the recursion limit.
"""

from __future__ import annotations

import json

import pytest

from tapas_mcp.llm import tool_reply
from tapas_mcp.ops import llm as llm_ops, planning_ops
from tests.agents.conftest import Agents, ok, py
from tests.agents.scenarios import (
    BATTERY_DOMAIN,
    BATTERY_INIT,
    BW_INIT_NL,
    BW_NL,
    COLOUR_DOMAIN,
    COLOUR_INIT,
    GRIPPERS_DOMAIN,
    GRIPPERS_INIT_TEMPLATE,
    SIZE_DOMAIN,
    SIZE_INIT,
)
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

COLOUR_QUESTIONS = [{"id": f"color_{b}", "question": f"What colour is block {b}?", "type": "string"}
                    for b in ("b1", "b2", "b3")]


async def _blocksworld(rt, agents, init=BLOCKSWORLD_INIT, domain=BLOCKSWORLD_DOMAIN):
    agents.add("domain_generator", py(domain))
    agents.add("initial_state_generator", py(init))
    agents.add("critic", ok(), ok())
    d = await llm_ops.generate_stage(rt, "domain", BW_NL)
    i = await llm_ops.generate_stage(rt, "initial_state", BW_INIT_NL, workspace=d.workspace)
    assert d.accepted and i.accepted, (d, i)
    assert (d.llm_usage.calls, i.llm_usage.calls) == (2, 2)  # generator + critic each
    return d.workspace


def _calls(agents: Agents, *results) -> int:
    """The LLM calls the results report, checked against the calls the scripted agents received (the
    blocksworld setup, two calls per stage, counted too when the results do not include it)."""
    reported = sum(r.llm_usage.calls for r in results)
    assert all(r.llm_usage.total_tokens > 0 for r in results if r.llm_usage.calls)
    setup = agents.total_calls() - reported
    assert setup in (0, 4), (setup, reported)
    return agents.total_calls()


async def test_figure1_colour_goal_adds_fluent_asks_user_then_solves(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    setup = rt.store.current_versions(ws)
    # the goal mentions colours the model lacks: the Goal Generator calls the tool ...
    agents.add("goal_generator", tool_reply(
        "missing_or_incorrect_fluent", fluent_name="color",
        fluent_description="the colour of each block (the goal refers to a blue and a red block)"))
    # ... the Domain Generator applies it; the Initial State Generator must now set colours: it asks
    agents.add("domain_generator", py(COLOUR_DOMAIN))
    agents.add("critic", ok(0.9))
    agents.add("initial_state_generator", tool_reply("ask_user", questions=COLOUR_QUESTIONS,
                                                     why="the colours of the blocks are not given"))
    first = await llm_ops.generate_stage(rt, "goal", "place the blue block on the red block", workspace=ws)
    assert first.status == "needs_input" and not first.accepted
    assert [q.id for q in first.questions] == ["color_b1", "color_b2", "color_b3"]
    rec = first.adaptations[0]
    assert (rec.tool, rec.requester, rec.target, rec.decision) == (
        "missing_or_incorrect_fluent", "goal_generator", "domain", "applied")
    assert rec.arguments["fluent_name"] == "color" and rec.version == 2
    # the domain gained the fluent as a new version with reason and diff; nothing was assumed
    versions = rt.store.current_versions(ws)
    assert versions == {"domain": 2, "initial_state": 1} and setup == {"domain": 1, "initial_state": 1}
    hist = sorted((h for h in rt.store.history(ws) if h.kind == "domain"), key=lambda h: h.version)
    assert hist[-1].author == "domain_generator" and "missing_or_incorrect_fluent" in hist[-1].reason
    assert '+color = Fluent("color", BoolType(), b=Block, c=Color)' in hist[-1].diff
    # the Goal Generator was offered the three adaptation tools; the pending questions are in state
    offered = {t.name for t in agents("goal_generator").requests[0].tools}
    assert offered == {"missing_or_incorrect_fluent", "action_modification", "missing_objects", "record_assumption"}
    mem = llm_ops.load_memory(rt, ws)
    assert mem.pending.stage == "initial_state" and mem.pending.steps == [{"stage": "goal"}]
    # both conversations wait: the goal generator's (for its request) and the init generator's (for the user)
    assert [(f.agent, f.pending[0].name) for f in mem.pending.frames] == [
        ("goal_generator", "missing_or_incorrect_fluent"), ("initial_state_generator", "ask_user")]
    assert first.resume == mem.pending.token
    size = len(json.dumps(rt.store.get_state(ws).state))
    assert size < 32_000, size  # scripted conversations are small (the state holds up to 4 MB for real ones)
    # the init generator was told why it had to regenerate
    regen_prompt = agents("initial_state_generator").requests[-1].messages[1].content
    assert "The domain changed" in regen_prompt and "color" in regen_prompt
    calls_before = {a: agents.calls(a) for a in ("domain_generator", "initial_state_generator", "goal_generator")}

    # the follow-up call with the answers resumes: initial state, then the goal
    agents.add("initial_state_generator", py(COLOUR_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b3, b1))  # blue block b3 on red block b1\n"))
    agents.add("critic", ok(), ok())
    second = await llm_ops.generate_stage(rt, "goal", None, workspace=ws,
                                          answers={"color_b1": "red", "color_b2": "green", "color_b3": "blue"})
    assert second.status == "accepted" and second.accepted, second
    assert [o.stage for o in second.stages] == ["initial_state", "goal"]
    assert rt.store.current_versions(ws) == {"domain": 2, "initial_state": 2, "goal": 1}
    # the same conversations continued: the init generator's next request carries its own ask_user call
    # and the answers as that call's result (the answers, not an assumption) ...
    init_req = agents("initial_state_generator").requests[-1].messages
    asked, answered = init_req[-2:]
    assert asked.tool_calls[0].name == "ask_user" and answered.tool_call_id == asked.tool_calls[0].id
    assert '"color_b1": "red"' in answered.content and "The domain changed" in init_req[1].content
    # ... and the goal generator's its fluent request and the (applied) result of it
    goal_req = agents("goal_generator").requests[-1].messages
    assert goal_req[-2].tool_calls[0].name == "missing_or_incorrect_fluent"
    assert goal_req[-1].role == "tool" and "applied by the domain_generator" in goal_req[-1].content
    # no earlier stage was regenerated: one more init reply and one more goal reply, no domain call
    assert {a: agents.calls(a) - n for a, n in calls_before.items()} == {
        "domain_generator": 0, "initial_state_generator": 1, "goal_generator": 1}
    assert llm_ops.load_memory(rt, ws).pending is None
    solved = await planning_ops.solve(rt, workspace=ws)
    assert solved.result.status == "solved" and solved.result.validation.valid is True
    assert agents.remaining() == {}
    assert _calls(agents, first, second) == 12


async def test_false_positive_request_is_rejected_and_domain_unchanged(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    before = rt.store.artifact(ws, "domain")
    agents.add("goal_generator", tool_reply("missing_or_incorrect_fluent", fluent_name="on_top_of",
                                            fluent_description="whether a block is on another block"))
    agents.add("domain_generator", tool_reply("reject_request", reason="the fluent `on` already represents this"))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\n"))
    agents.add("critic", ok())
    res = await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=ws)
    assert res.status == "accepted"
    rec = res.adaptations[0]
    assert rec.decision == "rejected" and "already represents" in rec.reason
    after = rt.store.artifact(ws, "domain")
    assert (after.version, after.text) == (before.version, before.text)
    # the rejection reached the Goal Generator as the tool result
    tool_msg = agents("goal_generator").requests[1].messages[-1]
    assert tool_msg.role == "tool" and "rejected by the domain_generator" in tool_msg.content
    assert _calls(agents, res) == 8


async def test_recursion_limit_bounds_agent_to_agent_requests(rt, attach):
    agents = Agents()
    rt = attach(agents, recursion_limit=2)
    ws = await _blocksworld(rt, agents)
    for n in range(3):
        agents.add("goal_generator", tool_reply("action_modification", action_name="stack",
                                                change_description=f"variant {n}"))
    agents.add("domain_generator", tool_reply("reject_request", reason="not needed"),
               tool_reply("reject_request", reason="still not needed"))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\n"))
    agents.add("critic", ok())
    res = await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=ws)
    assert [a.decision for a in res.adaptations] == ["rejected", "rejected", "refused_recursion_limit"]
    assert agents.calls("domain_generator") == 1 + 2  # setup + the two requests within the limit
    last_tool = agents("goal_generator").requests[3].messages[-1]
    assert last_tool.is_error and "recursion limit" in last_tool.content
    assert res.accepted and agents.remaining() == {}


async def test_size_constraint_action_modification_numeric_plan(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    agents.add("goal_generator", tool_reply(
        "action_modification", action_name="stack",
        change_description="a block can be stacked only on a larger block: add a numeric size per block "
                           "and the precondition size(x) < size(y)"))
    agents.add("domain_generator", py(SIZE_DOMAIN))
    agents.add("initial_state_generator", tool_reply("ask_user", questions=[
        {"id": f"size_{b}", "question": f"What is the size of block {b}?", "type": "integer"} for b in ("b1", "b2", "b3")]))
    agents.add("critic", ok())
    first = await llm_ops.generate_stage(
        rt, "goal", "stack b2 on b3; a block can be stacked only on a larger block", workspace=ws)
    assert first.status == "needs_input" and [q.type for q in first.questions] == ["integer"] * 3
    agents.add("initial_state_generator", py(SIZE_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\n"))
    agents.add("critic", ok(), ok())
    second = await llm_ops.generate_stage(rt, "goal", None, workspace=ws,
                                          answers={"size_b1": 3, "size_b2": 1, "size_b3": 2})
    assert second.accepted
    diff = max((h for h in rt.store.history(ws) if h.kind == "domain"), key=lambda h: h.version).diff
    assert '+size = Fluent("size", IntType(), b=Block)' in diff
    assert "+stack.add_precondition(LT(size(x), size(y)))" in diff
    assert "NUMERIC_FLUENTS" in " ".join(second.summary.features) or second.summary.numeric
    solved = await planning_ops.solve(rt, workspace=ws)
    assert solved.result.status == "solved" and solved.result.validation.valid is True
    # a numeric planner, or Fast Downward on the bounded-integer compilation
    assert solved.result.planner and ("fast-downward" not in solved.result.planner
                                      or solved.result.compiled == "bounded-integers")
    assert _calls(agents, first, second) == 12


async def test_battery_numeric_effects_goal_and_starting_level_asked(rt, attach):
    agents = Agents()
    rt = attach(agents)
    agents.add("domain_generator", py(GRIPPERS_DOMAIN))
    agents.add("initial_state_generator", py(GRIPPERS_INIT_TEMPLATE))
    agents.add("critic", ok(), ok())
    d = await llm_ops.generate_stage(rt, "domain", "grippers: a robot with two grippers moves balls between rooms")
    ws = d.workspace
    i = await llm_ops.generate_stage(rt, "initial_state", "robot1 and two balls in room_a; grippers free",
                                     workspace=ws)
    assert d.accepted and i.accepted
    goal_nl = "bring both balls to room_b; each move costs 5 battery units, keep at least 20"
    agents.add("goal_generator", tool_reply("missing_or_incorrect_fluent", fluent_name="battery",
                                            fluent_description="the robot's battery level; each move costs 5 units"))
    agents.add("domain_generator", py(BATTERY_DOMAIN))
    agents.add("initial_state_generator", tool_reply("ask_user", questions=[
        {"id": "battery_robot1", "question": "What is robot1's starting battery level?", "type": "integer"}]))
    agents.add("critic", ok())
    first = await llm_ops.generate_stage(rt, "goal", goal_nl, workspace=ws)
    assert first.status == "needs_input" and first.questions[0].id == "battery_robot1"
    assert "+move.add_decrease_effect(battery(r), 5)" in first.adaptations[0].diff
    agents.add("initial_state_generator", py(BATTERY_INIT))
    agents.add("goal_generator", py("problem.add_goal(at(ball1, room_b))\nproblem.add_goal(at(ball2, room_b))\n"
                                    "problem.add_goal(GE(battery(robot), 20))\n"))
    agents.add("critic", ok(), ok())
    second = await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"battery_robot1": 40})
    assert second.accepted
    assert "battery(robot1) >= 20" in " ".join(second.summary.goals) or any("battery" in g for g in second.summary.goals)
    solved = await planning_ops.solve(rt, workspace=ws)
    assert solved.result.status == "solved" and solved.result.validation.valid is True
    assert _calls(agents, d, i, first, second) == 12


async def test_missing_objects_goes_to_the_initial_state_generator(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    agents.add("goal_generator", tool_reply("missing_objects", object_type="Block",
                                            object_description="a fourth block b4 on the table, clear"))
    agents.add("initial_state_generator", py(BLOCKSWORLD_INIT + 'b4 = Object("b4", Block)\nproblem.add_object(b4)\n'
                                             "problem.set_initial_value(ontable(b4), True)\n"
                                             "problem.set_initial_value(clear(b4), True)\n"))
    agents.add("goal_generator", py("problem.add_goal(on(b4, b3))\n"))
    agents.add("critic", ok(), ok())
    res = await llm_ops.generate_stage(rt, "goal", "put b4 on b3", workspace=ws)
    assert res.accepted and res.adaptations[0].target == "initial_state" and res.adaptations[0].decision == "applied"
    assert rt.store.current_versions(ws) == {"domain": 1, "initial_state": 2, "goal": 1}
    assert "b4" in agents("goal_generator").requests[1].messages[-1].content  # new init code in the tool result


async def test_only_downstream_agents_can_request_upstream_changes(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    # the Domain Generator requests nothing (it may only record an assumption)
    assert [t.name for t in agents("domain_generator").requests[0].tools] == ["record_assumption"]
    assert {t.name for t in agents("initial_state_generator").requests[0].tools} == {
        "ask_user", "record_assumption", "missing_or_incorrect_fluent", "action_modification"}
    # an upstream agent answering a request may only apply or reject it
    agents.add("goal_generator", tool_reply("action_modification", action_name="stack", change_description="x"))
    agents.add("domain_generator", tool_reply("missing_objects", object_type="Block", object_description="b9"),
               tool_reply("reject_request", reason="no change needed"))
    agents.add("goal_generator", py("problem.add_goal(on(b2, b3))\n"))
    agents.add("critic", ok())
    res = await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=ws)
    assert [t.name for t in agents("domain_generator").requests[1].tools] == ["record_assumption", "reject_request"]
    wrong = agents("domain_generator").requests[2].messages[-1]
    assert wrong.is_error and "unknown tool 'missing_objects'" in wrong.content
    assert [a.decision for a in res.adaptations] == ["rejected"] and rt.store.current_versions(ws)["initial_state"] == 1


async def test_incomplete_answers_ask_again_without_llm_calls(rt, attach):
    agents = Agents()
    rt = attach(agents)
    ws = await _blocksworld(rt, agents)
    agents.add("goal_generator", tool_reply("missing_or_incorrect_fluent", fluent_name="color",
                                            fluent_description="block colours"))
    agents.add("domain_generator", py(COLOUR_DOMAIN))
    agents.add("critic", ok())
    agents.add("initial_state_generator", tool_reply("ask_user", questions=COLOUR_QUESTIONS))
    first = await llm_ops.generate_stage(rt, "goal", "place the blue block on the red block", workspace=ws)
    assert first.status == "needs_input"
    again = await llm_ops.generate_stage(rt, "goal", None, workspace=ws, answers={"color_b1": "red"})
    assert again.status == "needs_input" and [q.id for q in again.questions] == ["color_b2", "color_b3"]
    assert again.llm_usage.calls == 0
    assert llm_ops.load_memory(rt, ws).facts == {"color_b1": "red"}


def test_agent_options_from_env_and_prompts_are_data(tmp_path):
    from tapas_mcp.agents import system_prompt
    from tapas_mcp.config import AgentSettings, load_settings

    o = load_settings(env={"TAPAS_AGENT_TAU": "0.7", "TAPAS_AGENT_MAX_ITERATIONS": "5",
                           "TAPAS_AGENT_RECURSION_LIMIT": "4"}, home=str(tmp_path)).agent
    assert (o.tau, o.max_iterations, o.recursion_limit) == (0.7, 5, 4)
    assert AgentSettings() == AgentSettings(tau=0.8, max_iterations=3, recursion_limit=10)
    for agent in ("domain_generator", "initial_state_generator", "goal_generator"):
        p = system_prompt(agent)
        assert "{{" not in p and 'Problem("robot_delivery")' in p and "assum" in p.lower()
    assert "0.65" in system_prompt("critic", tau=0.65)


async def test_tool_turn_budget_is_a_hard_limit(rt, attach):
    from tapas_mcp.errors import TapasError

    agents = Agents()
    rt = attach(agents, max_tool_turns=1)
    ws = await _blocksworld(rt, agents)
    for _ in range(4):
        agents.add("goal_generator", tool_reply("missing_objects", object_type="Block", object_description="more"))
    agents.add("initial_state_generator", tool_reply("reject_request", reason="enough blocks"))
    with pytest.raises(TapasError) as err:
        await llm_ops.generate_stage(rt, "goal", "stack b2 on b3", workspace=ws)
    assert err.value.code == "agent_failed" and err.value.details["versions"] == {"domain": 1, "initial_state": 1}
    refused, nudge = agents("goal_generator").requests[2].messages[-2:]
    assert refused.is_error and "tool budget spent" in refused.content and "without tools" in nudge.content
