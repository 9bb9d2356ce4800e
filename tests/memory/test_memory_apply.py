"""The paper's VirtualHome memory scenario with a scripted LLM, and the decline guard."""

from __future__ import annotations

import json

from tapas_mcp.llm import LLMRequest, LLMResponse, Message, ScriptedBackend, ToolCall
from tapas_mcp.memory.apply import apply_memories
from tapas_mcp.memory.store import MemoryStore

FRIDGE = "for problems involving the fridge, append a goal to close the fridge"
CLOSE_ATOM = "(not (is_open fridge))"


def _judge(request: LLMRequest) -> LLMResponse:
    """A scripted judge: accepts a memory when the task really uses the fridge as a container."""
    user = request.messages[-1].content
    task = user.split("Retrieved memories:")[0].lower()
    ids = [line.split("id=")[1].split()[0] for line in user.splitlines() if line.startswith("- id=")]
    uses = ("fridge" in task or "refrigerator" in task) and "magnet" not in task
    decisions = [
        {"id": i, "accept": uses, "reason": "the task puts food in the fridge" if uses else "only a fridge magnet, no fridge is used"}
        for i in ids
    ]
    return LLMResponse(tool_calls=[ToolCall(id="c1", name="decide_memories", arguments={"decisions": decisions})])


def _goal_generator(task: str, memory_block: str) -> list[str]:
    """Stand-in for the goal state generator: its (scripted) LLM integrates the memory block."""
    llm = ScriptedBackend(
        lambda req: json.dumps(
            {"goals": ["(inside salmon fridge)", "(heated pie)"] + ([CLOSE_ATOM] if CLOSE_ATOM in req.messages[-1].content else [])}
        )
    )
    prompt = f"Task: {task}\n{memory_block}"
    resp = llm.complete(LLMRequest(messages=[Message.system("write the goal"), Message.user(prompt)]))
    return json.loads(resp.text)["goals"]


def test_virtualhome_fridge_memory(tmp_path):
    path = tmp_path / "mem"
    MemoryStore(path=path).store(FRIDGE, details=f"append the goal {CLOSE_ATOM}", scope="goal_generator")
    # "clear context": a new session opens the store again (with a client of its own)
    store = MemoryStore(path=path)
    judge = ScriptedBackend(_judge)

    task = "Put the salmon in the fridge and heat the pie in the microwave, then put the pie on the kitchen table."
    app = apply_memories(task, store, judge, agent="goal_generator")
    assert app.llm_consulted and [d.summary for d in app.accepted] == [FRIDGE]
    assert CLOSE_ATOM in app.instructions
    assert CLOSE_ATOM in _goal_generator(task, app.instructions)  # appended without being told

    unrelated = "Stack block a on block b and block b on block c."
    app2 = apply_memories(unrelated, store, judge, agent="goal_generator")
    assert app2.retrieved == [] and not app2.llm_consulted and app2.instructions == ""
    assert CLOSE_ATOM not in _goal_generator(unrelated, app2.instructions)
    assert judge.calls == 1  # the LLM is not asked when nothing is above the threshold


def test_lookalike_memory_is_declined_with_reason(tmp_path):
    store = MemoryStore(path=tmp_path / "mem")
    store.store(FRIDGE, details=CLOSE_ATOM)
    app = apply_memories("Pick up the fridge magnet box and place it on the shelf.", store, ScriptedBackend(_judge))
    assert len(app.retrieved) == 1 and app.retrieved[0].score > 0.5  # syntactically similar ...
    assert app.accepted == [] and "magnet" in app.declined[0].reason  # ... but declined, saying why


def test_no_llm_accepts_by_threshold_and_llm_errors_decline(tmp_path):
    store = MemoryStore(path=tmp_path / "mem")
    store.store(FRIDGE)
    task = "take the salmon out of the fridge"
    assert [d.accepted for d in apply_memories(task, store).retrieved] == [True]
    broken = ScriptedBackend([RuntimeError("boom")])
    app = apply_memories(task, store, broken)
    assert app.accepted == [] and "boom" in app.declined[0].reason
    text_reply = ScriptedBackend(lambda req: '{"decisions": [{"id": "%s", "accept": true, "reason": "uses fridge"}]}' % req.messages[-1].content.split("id=")[1].split()[0])
    assert [d.reason for d in apply_memories(task, store, text_reply).accepted] == ["uses fridge"]
