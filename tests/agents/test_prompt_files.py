"""The critic's, intent checker's and generators' messages come from their prompt files
(``resources/prompts``): editing a file changes what the LLM receives."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from tapas_mcp.agents.critic import Critic
from tapas_mcp.agents.intent import IntentChecker, IntentVerdict, SimStep, Simulation, evidence, revision_instruction
from tapas_mcp.config import AgentSettings
from tapas_mcp.agents.prompts import render
from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.agents.translator import Instruction
from tapas_mcp.agents.turns import AgentLLM
from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BROKEN_RUNTIME_DOMAIN

pytestmark = pytest.mark.anyio


def _session(llm: ScriptedBackend) -> SimpleNamespace:
    return SimpleNamespace(llm=lambda agent: AgentLLM(llm, agent), options=AgentSettings(), memory=AgentMemory())


def test_render_sections_absent_values_and_literal_values(edit_prompt):
    edit_prompt("t", "Head\n\n<!-- one -->\nA {{X}}.\n\nB {{Y}}.\n\n<!-- two -->\nC {{X}} {{Y}}.\n")
    assert render("t", "one", X="{{Y}}", Y="y") == "A {{Y}}.\n\nB y."  # a value is never expanded again
    assert render("t", "one", X="x", Y=None) == "A x."  # None: the paragraph is left out
    assert render("t", "two", X="x", Y=None) == ""
    assert render("t", "two", X="x", Y="") == "C x ."  # "" only leaves out a paragraph that is all empty


async def test_the_critics_request_is_its_prompt_file(edit_prompt):
    edit_prompt("critic.user", "Review {{STAGE}} by {{AUTHOR}} for {{TASK}}.\n\nContext: {{CONTEXT}}\n\n{{CODE}}\n")
    llm = ScriptedBackend([ok(0.7)] * 2)
    for context in ("(the domain)\n", ""):
        verdict = await Critic(_session(llm)).review(author="goal_generator", stage="goal", task=" the tower ",
                                                     code="x = 1\n", context=context)
        assert verdict.score == 0.7
    assert [r.messages[1].content for r in llm.requests] == [
        "Review goal by goal_generator for the tower.\n\nContext: (the domain)\n\nx = 1",
        "Review goal by goal_generator for the tower.\n\nx = 1"]


async def test_the_intent_checkers_request_and_revision_are_its_prompt_files(edit_prompt):
    edit_prompt("intent_checker.user", "{{TASK}} | {{PLAN}} | {{STATE}} | {{SIDE_EFFECTS}} | {{GOALS}}")
    edit_prompt("intent_checker.revision", "<!-- revise -->\nRound {{ROUND}}:\n{{VIOLATED}}\n\nSteps: {{STEPS}}\n\n"
                                           "({{FEEDBACK}})\n\n<!-- evidence -->\nseen: {{STEPS}}\n")
    llm = ScriptedBackend(['{"score": 0.2, "violated": ["the fridge is closed"], "feedback": "close it", '
                           '"steps": [{"step": 1, "action": "open", "why": "opens"}]}'])
    sim = Simulation(initial=[], final=["open(fridge)"],
                     steps=[SimStep(index=0, action="open", args=["fridge"], added=["open(fridge)"])])
    verdict = await IntentChecker(_session(llm)).check(
        descriptions={"goal": "fetch the milk"}, instructions=[Instruction(index=0, action="open", text="Open it.")],
        simulation=sim, goals=[])
    assert llm.requests[0].messages[1].content == ("- goal: fetch the milk | 1. open(fridge): Open it.\n"
                                                   "   adds open(fridge) | - open(fridge) | "
                                                   "- open(fridge): false -> true | (none)")
    step = "step 1 open(fridge): opens [simulated: adds open(fridge)]"
    assert revision_instruction(verdict, 2) == f"Round 2:\n- the fridge is closed\n\nSteps: - {step}\n\n(close it)"
    assert evidence(verdict, 2) == f"seen: {step}"
    assert revision_instruction(IntentVerdict(score=0.0), 1) == "Round 1:\n- (see the feedback)"


async def test_a_generators_messages_are_its_prompt_files(rt, attach, edit_prompt):
    edit_prompt("generator.user", "Write {{STAGE}}: {{DESCRIPTION}}\n\nInstruction: {{INSTRUCTION}}\n\n"
                                  "Revise:\n{{CURRENT}}\n")
    edit_prompt("generator.task", "Task: the {{PART}} of {{DESCRIPTION}}\n\nChange: {{TOOL}}\n")
    edit_prompt("generator.feedback", "<!-- fix -->\nFix {{STAGE}}:\n{{ISSUES}}\n\n"
                                      "<!-- revise -->\nσ {{SCORE}} < {{TAU}}: {{FEEDBACK}}\n")
    agents = Agents(domain_generator=[py(BROKEN_RUNTIME_DOMAIN), py(BLOCKSWORLD_DOMAIN), py(BLOCKSWORLD_DOMAIN)],
                    critic=[ok(0.4, "rename it"), ok(0.95)])
    res = await llm_ops.generate_stage(attach(agents, tau=0.8), "domain", "Blocksworld.")
    assert res.status == "accepted" and agents.remaining() == {}
    first, fix, revise = (r.messages[-1].content for r in agents("domain_generator").requests)
    assert agents("domain_generator").requests[0].messages[1].content == first == "Write domain: Blocksworld."
    assert fix.startswith("Fix domain:\n- [") and revise == "σ 0.40 < 0.8: rename it"
    assert agents("critic").requests[0].messages[1].content.startswith("Part under review")
    assert "Its task:\nTask: the planning domain of Blocksworld.\n" in agents("critic").requests[0].messages[1].content
