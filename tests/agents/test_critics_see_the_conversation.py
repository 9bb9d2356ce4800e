"""Issue 22: the critic (σ ≥ τ loop) and the intent checker see the questions the agents asked the
user and the user's answers (a floortile critic scored 0.7 for "not asking" the robots' colours after
the user had answered "any value works").

Scripted backends: these tests check what the critic and the checker are *shown*, never that a model
behaves."""

from __future__ import annotations

import pytest

from tapas_mcp.agents.session import MAX_ANSWER_CHARS, MAX_ANSWERS, AgentMemory
from tapas_mcp.llm import tool_reply
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.agents.test_ask_policy import COLOUR_Q, ROBOT_DOMAIN, ROBOT_GOAL, ROBOT_INIT, TASK

pytestmark = pytest.mark.anyio

ANSWER = "any value works"
QA_LINE = f"- What colour is robot r1 at the start? -> '{ANSWER}'  (answer id `colour_r1`)"
HEADING = "Questions the agents asked the user and the user's answers"


def _agents() -> Agents:
    return Agents(domain_generator=[py(ROBOT_DOMAIN)], critic=[ok()] * 3,
                  initial_state_generator=[tool_reply("ask_user", questions=COLOUR_Q, why="the colour is not given"),
                                           py(ROBOT_INIT.format(colour="red"))],
                  goal_generator=[py(ROBOT_GOAL)],
                  intent_checker=['{"score": 0.95, "violated": [], "feedback": "ok"}'])


def _critic_prompts(agents: Agents) -> dict[str, str]:
    """stage -> the critic's review request for it."""
    out = {}
    for req in agents("critic").requests:
        text = req.messages[1].content
        out[text.split("**")[1]] = text
    return out


async def test_the_critics_and_the_checker_see_the_answer_given_after_a_suspension(rt, attach):
    agents = _agents()
    rt = attach(agents)
    first = await llm_ops.plan_task(rt, *TASK)
    assert first.status == "needs_input" and [q.id for q in first.questions] == ["colour_r1"]
    done = await llm_ops.plan_task(rt, None, None, None, workspace=first.workspace, answers={"colour_r1": ANSWER})
    assert done.status == "solved", done.notes
    prompts = _critic_prompts(agents)
    # the domain was reviewed before anyone asked: no section; every later review shows the answer
    assert HEADING not in prompts["domain"]
    for stage in ("initial_state", "goal"):
        assert f"{HEADING} (settled: judge the code against them):\n{QA_LINE}\n" in prompts[stage], stage
    # the section sits between the task and the code, and the rubric says what it means
    isc = prompts["initial_state"]
    assert isc.index("Its task:") < isc.index(HEADING) < isc.index("```python")
    assert "Never lower the score for not asking" in agents("critic").requests[1].messages[0].content
    checker = agents("intent_checker").requests[0].messages
    assert QA_LINE in checker[1].content and "they settle what they answer" in checker[0].content
    # same number of calls as before the change: nothing is asked twice, nothing extra reviewed
    assert (first.llm_usage.calls, done.llm_usage.calls) == (3, 5) and agents.remaining() == {}


async def test_an_answer_given_during_the_generation_reaches_that_generations_critic(rt, attach):
    """Push elicitation: the answer arrives inside the Initial State Generator's conversation, after
    its task was written down; the critic still sees it (read when it reviews)."""
    asked: list[str] = []

    async def elicit(message, questions):
        asked.extend(q.id for q in questions)
        return {q.id: ANSWER for q in questions}

    agents = _agents()
    res = await llm_ops.plan_task(attach(agents), *TASK, elicit=elicit)
    assert res.status == "solved" and asked == ["colour_r1"], res.notes
    prompts = _critic_prompts(agents)
    assert QA_LINE in prompts["initial_state"] and QA_LINE in prompts["goal"]
    assert QA_LINE not in prompts["initial_state"].split("Its task:")[1].split(HEADING)[0]  # not in the task twice


def test_the_section_is_bounded():
    mem = AgentMemory(facts={f"q{i}": "x" * 1000 for i in range(MAX_ANSWERS + 5)},
                      questions={f"q{i}": f"question {i}?" for i in range(MAX_ANSWERS + 5)})
    lines = mem.facts_text().splitlines()
    assert len(lines) == MAX_ANSWERS + 1 and lines[0] == "- (5 earlier answer(s) not shown)"
    assert lines[1].startswith("- question 5? -> ") and lines[-1].endswith("(answer id `q44`)")
    assert max(len(x) for x in lines) <= 2 * MAX_ANSWER_CHARS + 40
    assert AgentMemory().facts_text() == ""
