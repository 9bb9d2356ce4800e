"""Scripted replies for smoke runs (``--scripted``, ``--write-gt-script``): the ground truth written
as UP code, answered per task path and agent. They exercise the mechanics; they say nothing about
any model."""

from __future__ import annotations

from typing import Any

from tapas_mcp.bench.common import ScriptBook
from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.bench.llmp.dataset import Dataset, pid
from tapas_mcp.errors import PDDLError
from tapas_mcp.llm import ScriptedBackend

__all__ = ["Tasks", "ground_truth_script", "scripted_factory"]


class Tasks:
    """workspace id -> task path (``(domain,)`` or ``(domain, "pNN")``) for the scripted backend."""

    def __init__(self) -> None:
        self.paths: dict[str, tuple[str, ...]] = {}


def scripted_factory(book: ScriptBook, tasks: Tasks):
    def answer(request):
        meta = request.metadata or {}
        ws = str(meta.get("workspace") or "")
        return book.reply(tasks.paths.get(ws, ()), str(meta.get("agent") or "?"), instance=ws)

    backend = ScriptedBackend(answer, model="scripted")
    return lambda agent: backend


def ground_truth_script(data: Dataset, domains: list[str], problems: list[int] | None, *, probe: bool = True) -> dict:
    """A bench script whose replies are the ground truth written as UP code (for smoke tests:
    it exercises the mechanics end to end; it says nothing about any model). A domain whose example
    PDDL does not parse gets no probe replies (its probe then fails; the domain still counts)."""
    def py(code: str) -> str:
        return f"Here is the code.\n```python\n{code}```\n"

    script: dict[str, Any] = {"*": {"critic": '{"score": 1.0, "feedback": "scripted: accepted"}',
                                    "intent_checker": '{"score": 1.0, "violated": [], "feedback": "scripted: no '
                                                      'requirement checked"}'}}
    for d in domains:
        numbers = problems or data.problems(d)
        first = data.problem_pddl(d, numbers[0])
        entry: dict[str, Any] = {"domain_generator": py(ground_truth_code(data.domain_pddl(d), first, name=d).domain)}
        if probe and data.has_example(d):
            try:
                ex = ground_truth_code(data.domain_pddl(d), data.example_pddl(d), name=d)
            except PDDLError:  # floortile's example PDDL uses robot2 and black without declaring them
                ex = None
            if ex is not None:
                entry["example"] = {"initial_state_generator": py(ex.initial_state), "goal_generator": py(ex.goal)}
        for n in numbers:
            c = ground_truth_code(data.domain_pddl(d), data.problem_pddl(d, n), name=d)
            entry[pid(n)] = {"initial_state_generator": py(c.initial_state), "goal_generator": py(c.goal)}
        script[d] = entry
    return script
