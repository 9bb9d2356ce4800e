"""The ``next_step`` text of a result, naming the tool to call: ops says what comes next as data
(:class:`~tapas_mcp.ops.models.NextCall`), the server names its tools here, so a renamed tool
changes one place."""

from __future__ import annotations

from pydantic import BaseModel

from tapas_mcp.ops.models import NextCall, Pointing
from tapas_mcp.results import Stage

__all__ = ["AFTER_STAGE", "next_step_text", "with_next_step"]

#: what to call once a stage is written (client-authored and LLM mode alike)
AFTER_STAGE: dict[Stage, str] = {
    Stage.DOMAIN: "write the initial state (objects and initial values) with generate_initial_state",
    Stage.INITIAL_STATE: "write the goal with generate_goal",
    Stage.GOAL: "call solve to compute and validate a plan",
}


def _generate(stage: Stage | None) -> str:
    return f"generate_{Stage(stage).value}"


def next_step_text(nxt: NextCall) -> str:
    """The text a client reads for ``nxt``."""
    stage = Stage(nxt.stage).value if nxt.stage is not None else ""
    match nxt.call:
        case "write":
            return AFTER_STAGE[Stage(nxt.stage)]
        case "fix_downstream":
            return f"the {stage} code no longer fits this {Stage(nxt.after).value}: fix it with {_generate(nxt.stage)}"
        case "create_first":
            return f"first create the {stage} ({_generate(nxt.stage)})"
        case "answer":
            return (f"answer the questions and call {_generate(nxt.stage)} again with `answers` ({{id: value}}) "
                    "and the same workspace")
        case "answer_adapt":
            then = f"call plan_task (or {_generate(nxt.stage)}) with the workspace and `answers`"
            if nxt.agent is None:
                return f"the change was applied; answer the questions, then {then}"
            return f"the {nxt.agent} asks first; the change is applied or rejected once you answer: {then}"
        case "solve":
            return "call solve with the workspace"
        case _:  # answer_plan
            return "answer the questions: call plan_task again with `answers` and the workspace"


def with_next_step(model: BaseModel) -> BaseModel:
    """``model`` with its ``next_step`` text rendered from its :class:`NextCall` (itself when it has none)."""
    if isinstance(model, Pointing) and model.next is not None:
        return model.model_copy(update={"next_step": next_step_text(model.next)})
    return model
