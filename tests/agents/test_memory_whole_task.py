"""Issue 14, memory recall from the whole task: the paper's kitchen task with the fridge named only in
the initial-state text gets the fridge-closed goal from memory; a syntactically close but unrelated
memory is declined with a reason. The Goal Generator's and the judge's replies are scripted (the
judge decides from the task it is shown)."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend
from tapas_mcp.memory import MemoryStore
from tapas_mcp.ops import llm as llm_ops
from tests.agents.conftest import Agents, ok, py
from tests.agents.test_memory_in_goal_generator import KITCHEN_DOMAIN, KITCHEN_INIT

pytestmark = pytest.mark.anyio

FRIDGE = "After taking items out of the fridge, always close the fridge door again before the task ends."
MAGNET = "When a fridge magnet falls off, stick the magnet back on the fridge door."
TASK = ("A kitchen: containers that open and close, items taken out of them and put on the table.",
        "The pie is inside the fridge, which is closed.",
        "Put the pie on the kitchen table.")


def judge(seen: list[str]):
    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        task = prompt.split("Retrieved memories:")[0]
        decisions = []
        for mid, summary in re.findall(r"id=(\S+) score=\S+: (.*)", prompt):
            if "magnet" in summary:
                decisions.append({"id": mid, "accept": "magnet" in task, "reason": "the task has no fridge magnet"})
            else:
                takes = "fridge" in task and "inside the fridge" in task
                decisions.append({"id": mid, "accept": takes,
                                  "reason": "the pie is taken out of the fridge" if takes else "no fridge here"})
        return LLMResponse(text=json.dumps({"decisions": decisions}))

    return reply


def goal_writer(prompts: list[str]):
    def reply(req: LLMRequest) -> LLMResponse:
        prompts.append(req.messages[-1].content)
        code = "problem.add_goal(on_table(pie))\n"
        if "close the fridge" in req.messages[-1].content:
            code += "problem.add_goal(Not(is_open(fridge)))\n"
        return LLMResponse(text=f"```python\n{code}```")

    return reply


async def test_the_fridge_in_the_initial_state_text_brings_the_fridge_closed_goal(rt, attach):
    store = MemoryStore(rt.settings, collection="issue14_whole_task", services=rt.chroma)  # its memories only
    store.store(FRIDGE, scope=None)
    store.store(MAGNET, scope=None)
    # the goal sentence alone does not reach the store's threshold: the old recall missed this memory
    alone = {h.entry.summary: h.score for h in store.recall(TASK[2], k=10, include_below=True)}
    assert alone[FRIDGE] < store.threshold

    judged, prompts = [], []
    agents = Agents(domain_generator=[py(KITCHEN_DOMAIN)], initial_state_generator=[py(KITCHEN_INIT)],
                    critic=[ok()] * 3)
    agents.backends["goal_generator"] = ScriptedBackend(goal_writer(prompts))
    agents.backends["memory_judge"] = ScriptedBackend(judge(judged))
    res = await llm_ops.plan_task(dataclasses.replace(attach(agents, intent_check=False), memory=store), *TASK)
    assert res.status == "solved", res.notes

    verdicts = {v.summary: v for o in res.stages for v in o.memory_verdicts}
    assert verdicts[FRIDGE].applied and verdicts[FRIDGE].score >= store.threshold
    assert verdicts[FRIDGE].reason == "the pie is taken out of the fridge"
    assert not verdicts[MAGNET].applied and verdicts[MAGNET].reason == "the task has no fridge magnet"
    # the judge and the Goal Generator saw the whole task: the initial-state text and the model's names
    assert "The pie is inside the fridge" in judged[0] and "fridge" in judged[0].split("Retrieved")[0]
    assert FRIDGE in prompts[0] and MAGNET not in prompts[0]
    assert "Not(is_open(fridge))" in rt.store.artifact(res.workspace, "goal").text
    assert "close_c" in [s.action for s in res.solve.plan]
    goal_stage = [o for o in res.stages if o.stage == "goal"][-1]
    assert goal_stage.memories == [FRIDGE] and len(goal_stage.memory_verdicts) >= 2
    assert res.llm_usage.agents["memory_judge"].calls == 1
