"""The Action Executor agent (paper §IV-C), by part: ``view`` (what the executor knows of a world),
``mapper`` (the deterministic grounding of a plan step on the skills), ``react`` (the executor: the
mapper first, the LLM's ReAct loop when a grounding is a guess or a skill fails) and ``records``
(what each step did)."""

from tapas_mcp.agents.execution.mapper import DeterministicMapper, StepPlan
from tapas_mcp.agents.execution.react import ActionExecutor, RunSkillArgs, StepDone, StepFailed
from tapas_mcp.agents.execution.records import GROUNDED_BY, STEP_ERROR_CODES, GroundedBy, RunSkill, SkillCall, StepRecord
from tapas_mcp.agents.execution.view import WorldView, match_object

__all__ = [
    "GROUNDED_BY",
    "STEP_ERROR_CODES",
    "ActionExecutor",
    "DeterministicMapper",
    "GroundedBy",
    "RunSkill",
    "RunSkillArgs",
    "SkillCall",
    "StepDone",
    "StepFailed",
    "StepPlan",
    "StepRecord",
    "WorldView",
    "match_object",
]
