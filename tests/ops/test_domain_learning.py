"""Issue 22's scripted-LLM case: a domain flaw found by the plan-intent check in problem 1 is fixed
once (the Goal Generator asks for an action_modification, the Domain Generator fixes the action),
the fix becomes the shared domain's next version (TAPAS_DOMAIN_UPDATES=auto), and problem 2,
started from the shared domain, has no revision round and needs fewer LLM calls (counted from the
backends). The replies are scripted functions of what each agent is shown: the checker flags the
flaw only when the *simulated* final state shows it, so what happens depends on the model, not on a
scripted fact. This tests the mechanics, never a model's capability."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend, tool_reply
from tapas_mcp.ops import domain_ops, llm as llm_ops
from tapas_mcp.ops.llm.port import open_workspace
from tests.agents.conftest import Agents, attach, ok, py, rt, settings  # noqa: F401 - fixtures
from tests.agents.test_memory_in_goal_generator import KITCHEN_DOMAIN, KITCHEN_INIT

pytestmark = pytest.mark.anyio

#: the barman-like flaw: taking an item out keeps it `inside` the container
FLAWED = KITCHEN_DOMAIN.replace("take.add_effect(inside(i, c), False)\n", "")
DOMAIN_NL = "A kitchen: containers that open and close; items are taken out of them and put on the table."
GOAL = "problem.add_goal(on_table(pie))\n"
FLAW_TEXT = "the pie is still inside the fridge after it was taken out"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _final_state(prompt: str) -> str:
    marker = "The final state after simulating the plan in the model:"
    return prompt.split(marker, 1)[1].split("The model's goal", 1)[0] if marker in prompt else prompt


def checker(req: LLMRequest) -> LLMResponse:
    facts = set(re.findall(r"^- (.+?)\s*$", _final_state(req.messages[-1].content), re.M))
    if {"inside(pie, fridge)", "on_table(pie)"} <= facts:
        return LLMResponse(text=json.dumps({"score": 0.2, "violated": [FLAW_TEXT],
                                            "feedback": "taking the pie out must end inside(pie, fridge)"}))
    return LLMResponse(text=json.dumps({"score": 0.95, "violated": [], "feedback": "ok"}))


def goal_writer(req: LLMRequest):
    """Writes the goal; after a violation that no goal can fix, asks the Domain Generator for the fix."""
    last = req.messages[-1]
    if last.role == "user" and FLAW_TEXT in last.content:
        return tool_reply("action_modification", action_name="take",
                          change_description="taking an item out of a container removes it from the container "
                                             "(effect inside(i, c) = False)")
    return py(GOAL)


def domain_writer(req: LLMRequest):
    text = "\n".join(m.content or "" for m in req.messages)
    return py(KITCHEN_DOMAIN if "removes it from the container" in text else FLAWED)


def _agents() -> Agents:
    agents = Agents()
    agents.backends.update({
        "domain_generator": ScriptedBackend(domain_writer), "initial_state_generator": ScriptedBackend(
            lambda req: py(KITCHEN_INIT)), "goal_generator": ScriptedBackend(goal_writer),
        "critic": ScriptedBackend(lambda req: ok()), "intent_checker": ScriptedBackend(checker)})
    return agents


def _calls(agents: Agents) -> int:
    return sum(len(b.requests) for b in agents.backends.values())


async def test_a_fix_found_in_problem_1_reaches_problem_2_without_a_revision_round(attach):
    agents = _agents()
    rt = attach(agents)
    rt = dataclasses.replace(rt, settings=rt.settings.with_(domain_updates="auto"))
    stage1 = await llm_ops.generate_stage(rt, "domain", DOMAIN_NL)
    assert stage1.accepted and rt.store.artifact(stage1.workspace, "domain").text.strip() == FLAWED.strip()
    assert domain_ops.publish_domain(rt, stage1.workspace, "kitchen-learn").version == 1
    assert rt.store.domain_version("kitchen-learn").description == DOMAIN_NL

    before = _calls(agents)
    p1 = await llm_ops.plan_task(rt, None, "The pie is inside the closed fridge.", "Put the pie on the table.",
                                 domain_ref="kitchen-learn")
    calls_1 = _calls(agents) - before
    assert p1.status == "solved", p1.notes
    assert p1.intent_check.verdict == "revised" and p1.intent_check.history[0].violated == [FLAW_TEXT]
    assert [a.tool for a in p1.adaptations] == ["action_modification"]
    assert p1.shared_domain.outcome == "applied" and p1.shared_domain.version == 2, p1.shared_domain
    assert p1.shared_domain.review.startswith("critic σ=0.90")  # the Domain Generator's critic reviewed it
    assert p1.llm_usage.calls == calls_1  # the review is counted in the call's usage too
    v2 = rt.store.domain_version("kitchen-learn")
    assert (v2.version, v2.origin_workspace) == (2, p1.workspace)
    assert "+take.add_effect(inside(i, c), False)" in v2.diff
    assert "domain" not in [o.stage for o in p1.stages[:1]]  # the domain was not generated again

    before = _calls(agents)
    p2 = await llm_ops.plan_task(rt, None, "The pie is inside the closed fridge.", "Put the pie on the table.",
                                 domain_ref="kitchen-learn")
    calls_2 = _calls(agents) - before
    assert p2.status == "solved" and rt.store.domain_link(p2.workspace).started_version == 2
    assert p2.intent_check.verdict == "satisfied" and p2.intent_check.revisions == 0
    assert p2.adaptations == [] and p2.shared_domain is None
    assert [o.stage for o in p2.stages] == ["initial_state", "goal"]
    assert calls_2 < calls_1, (calls_1, calls_2)
    # a continuation (answers, an MRTR retry) repeats the arguments: the workspace on that name is kept
    info, created, shared = open_workspace(rt, p2.workspace, "kitchen-learn")
    assert (info.id, created, shared) == (p2.workspace, False, None)
    print(f"LLM calls: problem 1 {calls_1} (flaw found and fixed), problem 2 {calls_2} (from the fix)")
