"""LLM mode in ops: the TAPAS agents behind generate_* (with a description), the adaptation tools,
``plan_task`` and the plan-intent check, in four parts:

* :mod:`~tapas_mcp.ops.llm.results` - the result models and their shaping;
* :mod:`~tapas_mcp.ops.llm.port` - :class:`OpsWorkspace`, the agents' port to the runtime, and the
  agents' memory in the workspace state;
* :mod:`~tapas_mcp.ops.llm.call` - one call: session, metered backends, its steps, their
  suspension (``needs_input``) and resume;
* :mod:`~tapas_mcp.ops.llm.intent` - the plan-intent loop of a call;
* :mod:`~tapas_mcp.ops.llm.api` - the entry points.

The names below are the package's public interface (the server's LLM tools and the benchmarks use
them; the agents' and LLM layer's names among them so that the server imports only ops).
"""

from tapas_mcp.agents.models import ADAPTATION_REQUESTS, Question
from tapas_mcp.llm import LLMUnavailable, SamplingRequest, SamplingResult, UsageSnapshot
from tapas_mcp.ops.agent_state import load_memory
from tapas_mcp.ops.llm.api import IntentRun, check_plan_intent, generate_stage, plan_task, request_change
from tapas_mcp.ops.llm.port import OpsWorkspace
from tapas_mcp.ops.llm.results import ADAPTATION_TOOLS, AdaptationResult, LLMAuthoringResult, PlanTaskResult

__all__ = [
    "LLMAuthoringResult",
    "AdaptationResult",
    "PlanTaskResult",
    "OpsWorkspace",
    "generate_stage",
    "request_change",
    "plan_task",
    "check_plan_intent",
    "IntentRun",
    "load_memory",
    "ADAPTATION_TOOLS",
    "ADAPTATION_REQUESTS",
    "Question",
    "LLMUnavailable",
    "SamplingRequest",
    "SamplingResult",
    "UsageSnapshot",
]
