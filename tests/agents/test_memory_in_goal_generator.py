"""The paper's VirtualHome memory test at the agent level: a stored correction ("for problems with the
fridge, close the fridge") reaches the Goal Generator of a later fridge task without being told, and an
unrelated task gets nothing. The goal generator's replies are scripted (behaviour, not capability)."""

from __future__ import annotations

import dataclasses

import json
import re

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend
from tapas_mcp.memory import MemoryStore
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.ops.authoring import submit_stage
from tests.agents.conftest import Agents, ok
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio

KITCHEN_DOMAIN = '''from unified_planning.shortcuts import *

Item = UserType("Item")
Container = UserType("Container")
is_open = Fluent("is_open", BoolType(), c=Container)
inside = Fluent("inside", BoolType(), i=Item, c=Container)
on_table = Fluent("on_table", BoolType(), i=Item)
holding = Fluent("holding", BoolType(), i=Item)

open_c = InstantaneousAction("open_c", c=Container)
open_c.add_effect(is_open(open_c.parameter("c")), True)
close_c = InstantaneousAction("close_c", c=Container)
close_c.add_effect(is_open(close_c.parameter("c")), False)
take = InstantaneousAction("take", i=Item, c=Container)
i, c = take.parameter("i"), take.parameter("c")
take.add_precondition(is_open(c))
take.add_precondition(inside(i, c))
take.add_effect(inside(i, c), False)
take.add_effect(holding(i), True)
put_on_table = InstantaneousAction("put_on_table", i=Item)
put_on_table.add_precondition(holding(put_on_table.parameter("i")))
put_on_table.add_effect(holding(put_on_table.parameter("i")), False)
put_on_table.add_effect(on_table(put_on_table.parameter("i")), True)

problem = Problem("kitchen")
for f in (is_open, inside, on_table, holding):
    problem.add_fluent(f, default_initial_value=False)
for a in (open_c, close_c, take, put_on_table):
    problem.add_action(a)
'''
KITCHEN_INIT = '''fridge = Object("fridge", Container)
pie = Object("pie", Item)
problem.add_objects([fridge, pie])
problem.set_initial_value(inside(pie, fridge), True)
'''
MEMORY = "For problems involving the fridge, append a goal to close the fridge afterwards."


def judge(req: LLMRequest) -> LLMResponse:
    """The scripted memory judge: a fridge memory applies when the task has a fridge."""
    task = req.messages[-1].content.split("Retrieved memories:")[0]
    ids = re.findall(r"id=(\S+) score=\S+: (.*)", req.messages[-1].content)
    decisions = [{"id": i, "accept": "fridge" in summary and "fridge" in task,
                  "reason": "the task has a fridge" if "fridge" in task else "no fridge in this task"}
                 for i, summary in ids]
    return LLMResponse(text=json.dumps({"decisions": decisions}))


def _goal_writer(seen: list[str]):
    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        if "pie" in prompt:
            code = "problem.add_goal(on_table(pie))\n"
            if "close the fridge" in prompt:  # the memory reached the agent
                code += "problem.add_goal(Not(is_open(fridge)))\n"
        else:
            code = "problem.add_goal(on(b1, b2))\n"
        return LLMResponse(text=f"```python\n{code}```")

    return reply


async def test_fridge_memory_reaches_the_goal_generator_and_unrelated_tasks_get_nothing(rt, attach):
    # this test's memories only: the session's default store is shared by every agent test, and a
    # memory left there would be recalled (and judged) in the tests that run after this one
    store = MemoryStore(rt.settings, collection="goal_generator_memory", services=rt.chroma)
    store.store(MEMORY, scope=None)
    seen: list[str] = []
    agents = Agents(critic=[ok(0.9), ok(0.9)])
    agents.backends["goal_generator"] = ScriptedBackend(_goal_writer(seen))
    agents.backends["memory_judge"] = ScriptedBackend(judge)
    rt = dataclasses.replace(attach(agents, tau=0.8), memory=store)

    ws = (await submit_stage(rt, "domain", KITCHEN_DOMAIN)).workspace
    assert (await submit_stage(rt, "initial_state", KITCHEN_INIT, workspace=ws)).accepted
    res = await llm_ops.generate_stage(rt, "goal", "put the pie from the fridge on the kitchen table", workspace=ws)
    assert res.accepted, res
    assert res.stages[-1].memories == [MEMORY]
    assert "procedural memory" in seen[0] and MEMORY in seen[0]
    goal_code = rt.store.artifact(ws, "goal").text
    assert "Not(is_open(fridge))" in goal_code  # appended without the task saying so

    ws2 = (await submit_stage(rt, "domain", BLOCKSWORLD_DOMAIN)).workspace
    assert (await submit_stage(rt, "initial_state", BLOCKSWORLD_INIT, workspace=ws2)).accepted
    res2 = await llm_ops.generate_stage(rt, "goal", "stack block b1 on block b2", workspace=ws2)
    assert res2.stages[-1].memories == []
    assert all(not v.applied for v in res2.stages[-1].memory_verdicts)  # recalled below the store's threshold at most: declined
    assert MEMORY not in seen[-1] and "procedural memory" not in seen[-1]
