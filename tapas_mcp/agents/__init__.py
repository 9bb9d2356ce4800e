"""The TAPAS agents (paper §III): Domain, Initial State and Goal State Generators, the Critic,
and tool-mediated adaptation between them.

* :mod:`~tapas_mcp.agents.turns` - the one turn loop every agent runs on (``AgentLLM``, ``Tool``,
  ``Toolbox``, ``Transcript``, ``converse``, ``ask``);
* :mod:`~tapas_mcp.agents.generators` - the generators and their loop (LLM -> code ->
  deterministic checks with feedback -> critic σ ≥ τ -> commit via ``submit_stage``);
* :mod:`~tapas_mcp.agents.critic` - rubric (correctness, coherence, completeness) -> σ, feedback;
* :mod:`~tapas_mcp.agents.session` - one call's session: LLM access, limits, progress, questions to
  the user, the agent-to-agent request channel, the per-workspace short-term memory, the replay of
  suspended conversations;
* :mod:`~tapas_mcp.agents.models` - ``Stage``, the ``ModelWorkspace`` protocol the agents work
  through (the ops layer implements it), the tools' argument models, outcomes, ``Conversation``;
* :mod:`~tapas_mcp.agents.translator` - plan abstraction: plan steps -> numbered instructions
  (deterministic template; the ``translator`` LLM with strict validation and template fallback);
* :mod:`~tapas_mcp.agents.prompts` - system prompts from ``resources/prompts`` (data files).

This package imports no ``tapas_mcp.ops``, ``tapas_mcp.server`` or ``mcp`` module; the entry points
are in :mod:`tapas_mcp.ops.llm`.
"""

from tapas_mcp.agents.critic import Critic, parse_verdict
from tapas_mcp.agents.generators import (
    GENERATORS,
    DomainGenerator,
    Generator,
    GoalGenerator,
    InitialStateGenerator,
    extract_code,
)
from tapas_mcp.agents.models import (
    ADAPTATION_REQUESTS,
    AdaptationRecord,
    AgentFailure,
    Commit,
    Conversation,
    CriticVerdict,
    ModelWorkspace,
    NeedsInput,
    PendingInput,
    Question,
    StageOutcome,
)
from tapas_mcp.agents.execution import ActionExecutor, DeterministicMapper, SkillCall, StepRecord, WorldView
from tapas_mcp.agents.prompts import system_prompt
from tapas_mcp.agents.validator import GoalCheck, Validator, Verdict, check_goal
from tapas_mcp.agents.session import AgentMemory, AgentSession
from tapas_mcp.agents.translator import (
    ActionSignatures,
    Instruction,
    TranslationOutcome,
    action_signatures,
    template_instructions,
    translate_steps,
)

__all__ = [
    "ADAPTATION_REQUESTS", "AdaptationRecord", "AgentFailure", "AgentMemory",
    "AgentSession", "Commit", "Conversation", "Critic", "CriticVerdict", "DomainGenerator", "GENERATORS",
    "Generator", "GoalGenerator", "InitialStateGenerator", "ModelWorkspace", "NeedsInput", "PendingInput",
    "Question", "StageOutcome",
    "extract_code", "parse_verdict", "system_prompt",
    "ActionSignatures", "Instruction", "TranslationOutcome", "action_signatures", "template_instructions",
    "translate_steps",
    "ActionExecutor", "DeterministicMapper", "SkillCall", "StepRecord", "WorldView",
    "GoalCheck", "Validator", "Verdict", "check_goal",
]
