"""MCP tools of the planning model: ``generate_domain``, ``generate_initial_state``, ``generate_goal``,
``load_pddl``, ``solve``, ``validate_plan``, ``get_workspace``, ``debug``.

``register(mcp, current)`` adds them to a server built by :func:`tapas_mcp.server.app.build_server`
(``current()`` is the runtime while the server runs; its ``llm`` services are the agents' backends). Thin adapters over ``tapas_mcp.ops``
through the shared :func:`~tapas_mcp.server._adapter.run_tool`.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Annotated, Any, Literal

from mcp.server.mcpserver import Context
from mcp_types import CallToolResult, ToolAnnotations
from pydantic import BaseModel, Field

from tapas_mcp.errors import InvalidInput
from tapas_mcp.ops import authoring, debug_ops, planning_ops
from tapas_mcp.ops.debug_ops import DebugResult
from tapas_mcp.ops.llm import LLMAuthoringResult
from tapas_mcp.ops.models import (
    PDDLLoadResult,
    SolveOutcome,
    ValidateOutcome,
    WorkspaceView,
)
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server import tools_agents
from tapas_mcp.server._adapter import fail as _fail
from tapas_mcp.server._adapter import progress_for, run_tool
from tapas_mcp.server._schemas import cap
from tapas_mcp.server.tools_domains import DomainRefArg

__all__ = ["register", "TOOL_NAMES"]

TOOL_NAMES = ("generate_domain", "generate_initial_state", "generate_goal", "load_pddl", "solve", "validate_plan",
              "get_workspace", "debug")


# --------------------------------------------------------------------------------------------
# adapter plumbing


def _rt(ctx: Context) -> Runtime:
    return ctx.request_context.lifespan_context.rt


async def _call(
    ctx: Context,
    tool: str,
    workspace: str | None,
    args_summary: dict[str, Any],
    fn: Callable[[Runtime], Awaitable[BaseModel]],
    *,
    heavy: bool = True,
) -> CallToolResult:
    """Run one tool through the shared adapter (limit, keep-alive progress, structured errors, call log)."""
    rt = _rt(ctx)
    return await run_tool(rt, tool, workspace, args_summary, lambda: fn(rt), progress=progress_for(ctx), heavy=heavy)


def _size(text: str | None) -> int | None:
    return None if text is None else len(text)


# --------------------------------------------------------------------------------------------
# parameter types (descriptions are part of the tool schemas)

WorkspaceArg = Annotated[
    str | None,
    Field(description="workspace id from an earlier result; omit for a new one", max_length=64),
]
WorkspaceReq = Annotated[str, Field(description="workspace id from an earlier result", max_length=64)]
CodeArg = Annotated[
    str | None,
    Field(description="UP Python code (client-authored mode)", json_schema_extra=cap("max_code_bytes")),
]
DescArg = Annotated[
    str | None,
    Field(description="natural-language description (LLM mode)", max_length=100_000),
]
ReasonArg = Annotated[str | None, Field(description="why this version (kept in the history)", max_length=2000)]
BaseVersionArg = Annotated[
    int | None,
    Field(description="the version you edited (a newer one is a conflict)", ge=1),
]
PDDLArg = Annotated[str | None, Field(description="PDDL text", json_schema_extra=cap("max_pddl_bytes"))]
PlannerArg = Annotated[Literal[planning_ops.PLANNER_CHOICES], Field(description=planning_ops.PLANNER_HELP)]
TimeoutArg = Annotated[float | None, Field(description="planner time limit in seconds", gt=0, le=3600)]
TitleArg = Annotated[str | None, Field(description="workspace title (sets or renames it)", max_length=200)]

_READ_ONLY = ToolAnnotations(read_only_hint=True, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_WRITE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_COMPUTE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=False)


# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------


def register(mcp: Any, current: Callable[[], Runtime]) -> None:
    """Add the planning-model tools to ``mcp``."""

    async def _stage_tool(ctx: Context, stage: str, tool: str, workspace, code, description, reason, base_version,
                          answers=None, title=None, domain_ref=None):
        if code is None:
            if description is None and not answers:
                return _fail(InvalidInput(f"{tool} needs `code` (UP Python) or `description`"), workspace)
            res = await tools_agents.generate_tool(current, ctx, stage, tool, description, workspace, answers,
                                                   domain_ref=domain_ref)
            ws = (res.structured_content or {}).get("workspace") if isinstance(res, CallToolResult) and not res.is_error \
                else None
            if title is not None and isinstance(ws, str):
                current().store.ensure(ws, title)
            return res
        return await _call(
            ctx, tool, workspace, {"code_chars": len(code), "reason": reason},
            lambda rt: authoring.submit_stage(rt, stage, code, workspace=workspace, reason=reason,
                                              base_version=base_version, title=title, domain_ref=domain_ref),
        )

    @mcp.tool(annotations=_WRITE, title="Generate / submit the planning domain")
    async def generate_domain(
        ctx: Context,
        code: CodeArg = None,
        description: DescArg = None,
        workspace: WorkspaceArg = None,
        reason: ReasonArg = None,
        base_version: BaseVersionArg = None,
        answers: tools_agents.AnswersArg = None,
        title: TitleArg = None,
    ) -> Annotated[CallToolResult, LLMAuthoringResult]:
        """Set the workspace's domain: UP types, fluents and actions, ending in `problem = Problem(...)`
        with the fluents and actions added. The code is checked (AST gate, sandboxed run, structural
        checks); only code that passes becomes a new version (with a diff to the previous one)."""
        return await _stage_tool(ctx, "domain", "generate_domain", workspace, code, description, reason, base_version,
                                 answers, title)

    @mcp.tool(annotations=_WRITE, title="Generate / submit the initial state")
    async def generate_initial_state(
        ctx: Context,
        workspace: WorkspaceArg = None,
        code: CodeArg = None,
        description: DescArg = None,
        reason: ReasonArg = None,
        base_version: BaseVersionArg = None,
        answers: tools_agents.AnswersArg = None,
        domain_ref: DomainRefArg = None,
    ) -> Annotated[CallToolResult, LLMAuthoringResult]:
        """Set the initial state: UP code that runs after the domain code (same namespace) and adds
        objects (`problem.add_object`) and initial values (`problem.set_initial_value`)."""
        return await _stage_tool(ctx, "initial_state", "generate_initial_state", workspace, code, description,
                                 reason, base_version, answers, domain_ref=domain_ref)

    @mcp.tool(annotations=_WRITE, title="Generate / submit the goal")
    async def generate_goal(
        ctx: Context,
        workspace: WorkspaceArg = None,
        code: CodeArg = None,
        description: DescArg = None,
        reason: ReasonArg = None,
        base_version: BaseVersionArg = None,
        answers: tools_agents.AnswersArg = None,
    ) -> Annotated[CallToolResult, LLMAuthoringResult]:
        """Set the goal: UP code that runs after the domain and initial-state code and calls
        `problem.add_goal(...)`."""
        return await _stage_tool(ctx, "goal", "generate_goal", workspace, code, description, reason, base_version,
                                 answers)

    @mcp.tool(annotations=_WRITE, title="Load PDDL into a workspace")
    async def load_pddl(
        ctx: Context,
        domain_pddl: Annotated[str | None, Field(description="PDDL domain text (or domain_ref)",
                                                 json_schema_extra=cap("max_pddl_bytes"))] = None,
        problem_pddl: PDDLArg = None,
        workspace: WorkspaceArg = None,
        title: TitleArg = None,
        domain_ref: DomainRefArg = None,
    ) -> Annotated[CallToolResult, PDDLLoadResult]:
        """Parse PDDL (domain and optionally problem) in a sandbox, summarise it and store it in a
        workspace. Known dialect quirks (`either` types, name clashes, undeclared constants) are
        normalised and reported in `notes`."""
        return await _call(
            ctx, "load_pddl", workspace, {"domain_chars": _size(domain_pddl), "problem_chars": _size(problem_pddl),
                                          "domain_ref": domain_ref},
            lambda rt: planning_ops.load_pddl(rt, domain_pddl, problem_pddl, workspace=workspace, title=title,
                                              domain_ref=domain_ref),
        )

    @mcp.tool(annotations=_COMPUTE, title="Solve and validate")
    async def solve(
        ctx: Context,
        workspace: WorkspaceArg = None,
        domain_pddl: PDDLArg = None,
        problem_pddl: PDDLArg = None,
        planner: PlannerArg = "auto",
        timeout_s: TimeoutArg = None,
        debug: Annotated[bool, Field(description="run the solver-debugger when a UP-code model fails (no build, "
                                                 "unsolvable, unsupported, invalid plan; needs an LLM)")] = True,
        title: TitleArg = None,
        domain_ref: DomainRefArg = None,
    ) -> Annotated[CallToolResult, SolveOutcome]:
        """Compute a plan for the workspace's model (or for PDDL text given here, kept in the given
        workspace or, if solved, a new one) and validate it. Returns status (solved / unsolvable / timeout / unsupported /
        error), which planner ran and why, the steps, cost, timings and the validation. For UP-code
        workspaces a modelling failure invokes the solver-debugger (see `debug`) when an LLM is configured."""
        return await _call(
            ctx, "solve", workspace,
            {"domain_chars": _size(domain_pddl), "problem_chars": _size(problem_pddl), "planner": planner,
             "timeout_s": timeout_s, "domain_ref": domain_ref},
            lambda rt: (debug_ops.solve_with_debug(rt, workspace=workspace, domain_pddl=domain_pddl,
                                                   problem_pddl=problem_pddl, planner=planner, timeout_s=timeout_s,
                                                   title=title, domain_ref=domain_ref)
                        if debug else
                        planning_ops.solve(rt, workspace=workspace, domain_pddl=domain_pddl,
                                           problem_pddl=problem_pddl, planner=planner, timeout_s=timeout_s,
                                           title=title, domain_ref=domain_ref)),
        )

    @mcp.tool(annotations=_READ_ONLY, title="Validate a plan")
    async def validate_plan(
        ctx: Context,
        plan: Annotated[str | list[planning_ops.PlanStepIn | Annotated[str, Field(max_length=10_000)]],
                        Field(description="plan text, one action per line ('(move a b)' or 'move(a, b)'), "
                                          "or a list of such lines or of steps (a solve result's `plan`)",
                              max_length=1_000_000)],
        workspace: WorkspaceArg = None,
        domain_pddl: PDDLArg = None,
        problem_pddl: PDDLArg = None,
    ) -> Annotated[CallToolResult, ValidateOutcome]:
        """Check a plan against the workspace's model or against PDDL ground truth: applicability of
        every step, the first failing step and the unsatisfied goals."""
        return await _call(
            ctx, "validate_plan", workspace, {"plan_chars": len(plan) if isinstance(plan, str) else None,
                                              "plan_steps": None if isinstance(plan, str) else len(plan)},
            lambda rt: planning_ops.validate(rt, plan, workspace=workspace, domain_pddl=domain_pddl,
                                             problem_pddl=problem_pddl),
        )

    @mcp.tool(annotations=_READ_ONLY, title="Show a workspace")
    async def get_workspace(ctx: Context, workspace: WorkspaceReq) -> Annotated[CallToolResult, WorkspaceView]:
        """Versions of every artifact, whether the model is complete, the last plan's status and the
        resource URIs with the full texts."""

        async def run(rt: Runtime) -> WorkspaceView:
            return planning_ops.view(rt, workspace)

        return await _call(ctx, "get_workspace", None, {}, run, heavy=False)

    @mcp.tool(annotations=_COMPUTE, title="Debug a model (solver-debugger with UP documentation retrieval)")
    async def debug(
        ctx: Context,
        workspace: WorkspaceReq,
        max_rounds: Annotated[int, Field(description="fix attempts before giving up", ge=1, le=10)] = 3,
    ) -> Annotated[CallToolResult, DebugResult]:
        """Build, solve and validate the workspace's UP code; on a failure (code issues, unsolvable,
        unsupported, invalid plan) retrieve UP documentation passages, let the LLM propose the corrected
        code of one part, submit it through the usual checks (new version by 'debugger', with diff) and
        retry. Returns every round (passages used, diff, accepted) and the final solve. Needs an LLM."""

        async def run(rt: Runtime) -> DebugResult:
            return await debug_ops.debug_workspace(
                rt, workspace, max_rounds=max_rounds)

        return await _call(ctx, "debug", workspace, {"max_rounds": max_rounds}, run)
