"""The simulated user who answers the agents' questions during a run (``--user``)."""

from __future__ import annotations

import asyncio
import json
import re
from typing import Any

from tapas_mcp.agents.prompts import system_prompt
from tapas_mcp.bench.common import BenchError
from tapas_mcp.llm.types import LLMRequest, Message

__all__ = ["MAX_USER_ROUNDS", "USER_MODES", "BenchUser", "default_answer"]

USER_MODES = ("defaults", "oracle", "none")
#: answer rounds per stage before the record ends (an agent that keeps asking)
MAX_USER_ROUNDS = 3
_PDDL_ATOM = re.compile(r"\(\s*:?[\w-]+(?:\s+[^()\s]+)*\s*\)")


class BenchUser:
    """Answers the agents' questions (``needs_input``) so the record continues.

    ``defaults``: every question gets :func:`default_answer` ("not stated in the task; use the
    natural default ..."). ``oracle``: an LLM user-simulator (the configuration's backend, agent
    ``user_simulator``, prompt ``resources/prompts/user_simulator.md``) that sees the ground-truth
    problem PDDL and the task text and answers only the questions asked, in words; an answer that
    still contains PDDL atoms is rewritten to words (``(on a b)`` -> ``on a b``) and flagged.
    ``none``: no answers (the record ends as ``formulation_error``).
    """

    def __init__(self, mode: str) -> None:
        if mode not in USER_MODES:
            raise BenchError(f"--user must be one of {', '.join(USER_MODES)}")
        self.mode = mode

    async def answer(self, questions: list[Any], *, services: Any, workspace: str, gt_problem: str,
                     task_text: str) -> tuple[dict[str, Any], dict[str, Any]]:
        """(answers by question id, what to record about this round)."""
        asked = [{"id": q.id, "question": q.question, "type": q.type} for q in questions]
        if self.mode == "defaults":
            text = default_answer()
            return {q.id: text for q in questions}, {"questions": asked, "answers": {q.id: text for q in questions},
                                                      "by": "defaults"}

        prompt = (f"The task text the assistant was given:\n{task_text.strip()}\n\n"
                  f"The true problem (ground-truth PDDL, for you only):\n{gt_problem.strip()}\n\n"
                  "The assistant's questions (JSON):\n" + json.dumps(asked, indent=1))
        req = LLMRequest(messages=[Message.system(system_prompt("user_simulator")), Message.user(prompt)],
                         response_format="json", metadata={"agent": "user_simulator", "workspace": workspace})
        backend = services.backend("user_simulator")
        reply = await asyncio.to_thread(backend.complete, req)
        got = _json_object(reply.text)
        answers: dict[str, Any] = {}
        notes = []
        for q in questions:
            if q.id not in got:
                answers[q.id] = default_answer()
                notes.append(f"{q.id}: not answered by the simulator (default given)")
                continue
            value = got[q.id]
            if isinstance(value, str) and _PDDL_ATOM.search(value):
                value = _PDDL_ATOM.sub(lambda m: m.group(0).strip("() ").replace(":", ""), value)
                notes.append(f"{q.id}: PDDL in the answer rewritten to words")
            answers[q.id] = value if isinstance(value, (str, int, float, bool)) else json.dumps(value)
        info = {"questions": asked, "answers": answers, "by": "oracle",
                "llm_tokens": reply.usage.total_tokens}
        if notes:
            info["notes"] = notes
        return answers, info


def default_answer() -> str:
    """The ``--user defaults`` answer (``resources/prompts/user_defaults.md``)."""
    return system_prompt("user_defaults").strip()


def _json_object(text: str) -> dict[str, Any]:
    """The first JSON object in a reply (``{}`` when there is none)."""
    start = text.find("{")
    while start != -1:
        try:
            obj, _ = json.JSONDecoder().raw_decode(text[start:])
            if isinstance(obj, dict):
                return obj
        except ValueError:
            pass
        start = text.find("{", start + 1)
    return {}
