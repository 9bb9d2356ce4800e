"""The MCP surface: thin adapters from MCP tools/resources to the plain functions in ``tapas_mcp.ops``.

This is the only package that imports ``mcp``. Every tool:

* takes described, typed parameters (pydantic validates them; unknown arguments are rejected);
* returns a pydantic model as structured content (so the tool advertises an ``outputSchema``);
* turns every :class:`~tapas_mcp.errors.TapasError` into ``isError: true`` with a structured
  :class:`~tapas_mcp.ops.models.ToolError` (code, message, hint) — never a crash, never a traceback;
* keeps long calls alive with progress notifications (clients cut silent calls at ~60 s).
"""

from __future__ import annotations

import json
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import anyio
from mcp.server import MCPServer
from mcp.server.mcpserver import Context
from mcp.server.mcpserver.exceptions import ResourceError
from mcp.server.mcpserver.exceptions import ResourceNotFoundError
from mcp.server.mcpserver.exceptions import ToolError as MCPToolError
from mcp_types import CallToolResult, ToolAnnotations
from pydantic import BaseModel, Field, ValidationError

from tapas_mcp import __version__
from tapas_mcp.config import Settings, load_settings
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.ops import authoring, debug_ops, planning_ops
from tapas_mcp.ops.debug_ops import DebugResult
from tapas_mcp.ops.llm_ops import LLMAuthoringResult
from tapas_mcp.ops.models import (
    PDDLLoadResult,
    SolveOutcome,
    ValidateOutcome,
    WorkspaceView,
)
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server import tools_agents, tools_memory, tools_world
from tapas_mcp.server import tools_translate
from tapas_mcp.server import tools_execute
from tapas_mcp.server._adapter import fail as _fail
from tapas_mcp.server._adapter import progress_for, run_tool

__all__ = ["build_server", "AppContext"]

log = logging.getLogger("tapas_mcp.server")

INSTRUCTIONS = """\
TAPAS-MCP turns planning tasks into verified plans with Unified Planning (UP).
Workflow (client-authored mode, no LLM needed on the server):
  1. generate_domain(code=...)        UP Python: types, fluents, actions, `problem = Problem(...)`
  2. generate_initial_state(workspace, code=...)   objects and initial values
  3. generate_goal(workspace, code=...)            problem.add_goal(...)
  4. solve(workspace)                  planner chosen from the problem kind; the plan is validated
Or: solve(domain_pddl=..., problem_pddl=...) directly. Every result carries `workspace`; pass it on.
Full texts (code, PDDL, plan, history with diffs) are resources under tapas://workspaces/{id}/...
A generic UP example is at tapas://examples/domain.py (and initial_state.py, goal.py).
"""

RESOURCE_ROOT = Path(__file__).resolve().parents[2] / "resources"


@dataclass
class AppContext:
    rt: Runtime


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
    Field(description="workspace id from an earlier result; omit to create a new workspace", max_length=64),
]
WorkspaceReq = Annotated[str, Field(description="workspace id from an earlier result", max_length=64)]
CodeArg = Annotated[
    str | None,
    Field(description="UP Python code written by the client (client-authored mode)", max_length=400_000),
]
DescArg = Annotated[
    str | None,
    Field(description="natural-language description (LLM mode: needs a configured LLM backend)", max_length=100_000),
]
ReasonArg = Annotated[str | None, Field(description="why this version (kept in the history)", max_length=2000)]
BaseVersionArg = Annotated[
    int | None,
    Field(description="optimistic concurrency: the version you edited; a newer current version is a conflict", ge=1),
]
PDDLArg = Annotated[str | None, Field(description="PDDL text", max_length=4_000_000)]
PlannerArg = Annotated[
    Literal["auto", "fast-downward", "fast-downward-opt", "fast-downward-hmax", "enhsp", "tamer"],
    Field(description="planner; 'auto' picks Fast Downward for classical problems (raced after 3 s by an h^max-ordered configuration) and ENHSP (Tamer as fallback) for numeric ones"),
]
TimeoutArg = Annotated[float | None, Field(description="planner time limit in seconds", gt=0, le=3600)]
TitleArg = Annotated[str | None, Field(description="title of the workspace (names a new one; renames the given one)",
                                       max_length=200)]

_READ_ONLY = ToolAnnotations(read_only_hint=True, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_WRITE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=True, open_world_hint=False)
_COMPUTE = ToolAnnotations(read_only_hint=False, destructive_hint=False, idempotent_hint=False, open_world_hint=False)


# --------------------------------------------------------------------------------------------


class _StrictMCPServer(MCPServer):
    """MCPServer whose tools reject unknown arguments and report argument errors as structured data."""

    async def call_tool(self, name: str, arguments: dict[str, Any], context=None):
        tool = self._tool_manager.get_tool(name)
        if tool is not None and isinstance(arguments, dict):
            known = set((tool.parameters or {}).get("properties", {}))
            unknown = sorted(set(arguments) - known)
            if unknown:
                return _fail(InvalidInput(
                    f"{name} does not take the argument(s) {', '.join(map(repr, unknown))}",
                    hint=f"known arguments: {', '.join(sorted(known))}", details={"unknown": unknown},
                ), None)
        try:
            return await super().call_tool(name, arguments, context)
        except MCPToolError as exc:
            cause = exc.__cause__
            if isinstance(cause, ValidationError):
                problems = [
                    {"field": ".".join(str(p) for p in e["loc"]), "problem": e["msg"]} for e in cause.errors()[:20]
                ]
                text = "; ".join(f"{p['field']}: {p['problem']}" for p in problems)
                return _fail(InvalidInput(f"invalid arguments for {name}: {text}",
                                          hint="see the tool's input schema", details={"errors": problems}), None)
            raise


def build_server(settings: Settings | None = None, *, warm: bool = False) -> MCPServer:
    """Create the MCP server. The runtime (store, sandbox pool) lives in the lifespan.

    ``warm=True`` (the CLI's ``serve``) starts the sandbox zygotes while the client connects, so the
    first tool call does not pay the ~1.5 s Unified Planning import.
    """

    from tapas_mcp.world import WorldManager

    holder: dict[str, Runtime] = {}
    world_manager = WorldManager()  # cheap: world processes start on first use

    @asynccontextmanager
    async def lifespan(server: MCPServer) -> AsyncIterator[AppContext]:
        rt = Runtime.open(settings or load_settings())
        holder["rt"] = rt
        if warm:
            await anyio.to_thread.run_sync(rt.pool.warm)
        try:
            yield AppContext(rt=rt)
        finally:
            holder.pop("rt", None)
            try:
                world_manager.close()
            finally:
                rt.close()

    mcp = _StrictMCPServer(
        name="tapas-mcp",
        title="TAPAS-MCP",
        instructions=INSTRUCTIONS,
        version=__version__,
        lifespan=lifespan,
    )

    async def _stage_tool(ctx: Context, stage: str, tool: str, workspace, code, description, reason, base_version,
                          answers=None, title=None):
        if code is None:
            if description is None and not answers:
                return _fail(InvalidInput(f"{tool} needs `code` (UP Python) or `description`"), workspace)
            rt, progress = _rt(ctx), progress_for(ctx)  # one progress stream for keep-alive and agents
            res = await run_tool(
                rt, tool, workspace, {"description_chars": len(description or ""), "answers": sorted(answers or {})},
                lambda: tools_agents.llm_generate(ctx, rt, stage, description, workspace, answers, progress),
                progress=progress,
            )
            ws = (res.structured_content or {}).get("workspace") if not res.is_error else None
            if title is not None and isinstance(ws, str):
                rt.store.ensure(ws, title)
            return res
        return await _call(
            ctx, tool, workspace, {"code_chars": len(code), "reason": reason},
            lambda rt: authoring.submit_stage(rt, stage, code, workspace=workspace, reason=reason,
                                              base_version=base_version, title=title),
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
    ) -> Annotated[CallToolResult, LLMAuthoringResult]:
        """Set the initial state: UP code that runs after the domain code (same namespace) and adds
        objects (`problem.add_object`) and initial values (`problem.set_initial_value`)."""
        return await _stage_tool(ctx, "initial_state", "generate_initial_state", workspace, code, description,
                                 reason, base_version, answers)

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
        domain_pddl: Annotated[str, Field(description="PDDL domain text", max_length=4_000_000)],
        problem_pddl: PDDLArg = None,
        workspace: WorkspaceArg = None,
        title: TitleArg = None,
    ) -> Annotated[CallToolResult, PDDLLoadResult]:
        """Parse PDDL (domain and optionally problem) in a sandbox, summarise it and store it in a
        workspace. Known dialect quirks (`either` types, name clashes, undeclared constants) are
        normalised and reported in `notes`."""
        return await _call(
            ctx, "load_pddl", workspace, {"domain_chars": len(domain_pddl), "problem_chars": _size(problem_pddl)},
            lambda rt: planning_ops.load_pddl(rt, domain_pddl, problem_pddl, workspace=workspace, title=title),
        )

    @mcp.tool(annotations=_COMPUTE, title="Solve and validate")
    async def solve(
        ctx: Context,
        workspace: WorkspaceArg = None,
        domain_pddl: PDDLArg = None,
        problem_pddl: PDDLArg = None,
        planner: PlannerArg = "auto",
        timeout_s: TimeoutArg = None,
        debug: Annotated[bool, Field(description="on a modelling failure of a UP-code workspace (does not build, "
                                                 "unsolvable, unsupported, invalid plan) run the solver-debugger "
                                                 "(needs an LLM; skipped without one)")] = True,
        title: TitleArg = None,
    ) -> Annotated[CallToolResult, SolveOutcome]:
        """Compute a plan for the workspace's model (or for PDDL text given here, stored in a new or the
        given workspace) and validate it. Returns status (solved / unsolvable / timeout / unsupported /
        error), which planner ran and why, the steps, cost, timings and the validation. For UP-code
        workspaces a modelling failure invokes the solver-debugger (see `debug`) when an LLM is configured."""
        return await _call(
            ctx, "solve", workspace,
            {"domain_chars": _size(domain_pddl), "problem_chars": _size(problem_pddl), "planner": planner,
             "timeout_s": timeout_s},
            lambda rt: (debug_ops.solve_with_debug(rt, workspace=workspace, domain_pddl=domain_pddl,
                                                   problem_pddl=problem_pddl, planner=planner, timeout_s=timeout_s,
                                                   services=tools_agents.services_from_holder(holder, rt), title=title)
                        if debug else
                        planning_ops.solve(rt, workspace=workspace, domain_pddl=domain_pddl,
                                           problem_pddl=problem_pddl, planner=planner, timeout_s=timeout_s,
                                           title=title)),
        )

    @mcp.tool(annotations=_READ_ONLY, title="Validate a plan")
    async def validate_plan(
        ctx: Context,
        plan: Annotated[str | list[planning_ops.PlanStepIn | Annotated[str, Field(max_length=10_000)]],
                        Field(description="the plan: text with one action per line ('(move a b)' or 'move(a, b)'), "
                                          "or a list of steps - the `plan` of a solve result - or of such lines",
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
                rt, workspace, max_rounds=max_rounds, services=tools_agents.services_from_holder(holder, rt))

        return await _call(ctx, "debug", workspace, {"max_rounds": max_rounds}, run)

    tools_agents.register(mcp, holder)
    tools_translate.register(mcp, holder)
    tools_world.register(mcp, lambda: world_manager)
    tools_execute.register(mcp, holder, lambda: world_manager)
    tools_memory.register(mcp, lambda: holder.get("rt"))
    _register_resources(mcp, holder)
    return mcp


# --------------------------------------------------------------------------------------------
# resources


def _resource_text(rt: Runtime, workspace: str, name: str) -> str:
    store = rt.store
    try:
        store.get(workspace)
    except TapasError as exc:  # unknown or malformed id: -32602 (invalid params), not "internal error"
        raise ResourceNotFoundError(exc.message) from None
    kinds = {"domain.py": "domain", "initial_state.py": "initial_state", "goal.py": "goal"}
    if name in kinds:
        art = store.artifact(workspace, kinds[name])
        if art is None:
            raise ResourceError(f"workspace {workspace} has no {kinds[name]} code yet")
        return art.text
    if name in ("domain.pddl", "problem.pddl"):
        versions = store.current_versions(workspace)
        if "domain" in versions:
            build = store.latest_build(workspace)
            key = "domain_pddl" if name == "domain.pddl" else "problem_pddl"
            text = build.build.get(key) if build else None
            if not text:
                raise ResourceError(f"workspace {workspace} has no {name} yet (its code has not built to that stage)")
            return text
        art = store.artifact(workspace, "domain_pddl" if name == "domain.pddl" else "problem_pddl")
        if art is None:
            raise ResourceError(f"workspace {workspace} has no {name}")
        return art.text
    if name == "plan":
        plan = store.latest_plan(workspace)
        if plan is None:
            raise ResourceError(f"workspace {workspace} has no plan yet: call solve")
        res = plan.result
        lines = [f"; status: {res.get('status')}  planner: {res.get('planner')}  "
                 f"valid: {(res.get('validation') or {}).get('valid')}"]
        lines += ["(" + " ".join([s["action"], *s.get("args", [])]) + ")" for s in res.get("plan", [])]
        return "\n".join(lines) + "\n"
    if name == "history":
        return json.dumps([v.model_dump(mode="json") for v in store.history(workspace)], indent=1)
    if name == "calls":
        return json.dumps([c.model_dump(mode="json") for c in store.calls(workspace, 200)], indent=1)
    raise ResourceError(f"unknown resource {name!r}")  # pragma: no cover - templates are fixed


def _register_resources(mcp: MCPServer, holder: dict[str, Runtime]) -> None:
    def current() -> Runtime:
        try:
            return holder["rt"]
        except KeyError:
            raise ResourceError("the server is not running") from None

    @mcp.resource("tapas://workspaces", name="workspaces", mime_type="application/json",
                  description="all workspaces (id, title, timestamps)")
    async def list_workspaces() -> str:
        return json.dumps([w.model_dump(mode="json") for w in current().store.list(limit=500)], indent=1)

    def make(name: str, mime: str, description: str) -> None:
        uri = "tapas://workspaces/{workspace}/" + name

        async def read(workspace: str) -> str:
            return _resource_text(current(), workspace, name)

        read.__name__ = "read_" + name.replace(".", "_")
        mcp.resource(uri, name=name, mime_type=mime, description=description)(read)

    make("domain.py", "text/x-python", "current domain code (UP Python)")
    make("initial_state.py", "text/x-python", "current initial-state code (UP Python)")
    make("goal.py", "text/x-python", "current goal code (UP Python)")
    make("domain.pddl", "text/plain", "domain PDDL of the current model")
    make("problem.pddl", "text/plain", "problem PDDL of the current model")
    make("plan", "text/plain", "the last plan (PDDL action syntax) with its status")
    make("history", "application/json", "every version of every artifact, with author, reason and diff")
    make("calls", "application/json", "log of tool calls on this workspace")

    @mcp.resource("tapas://workspaces/{workspace}/storyboard.png", name="storyboard.png", mime_type="image/png",
                  description="storyboard of the last plan execution (key steps in the world, captioned)")
    async def read_storyboard_png(workspace: str) -> bytes:
        from tapas_mcp.ops.storyboard import load_storyboard

        try:
            return load_storyboard(current(), workspace)
        except TapasError as exc:
            raise ResourceError(exc.message) from None

    for example in ("domain.py", "initial_state.py", "goal.py"):

        def add(example: str = example) -> None:
            async def read_example() -> str:
                path = RESOURCE_ROOT / "examples" / example
                try:
                    return path.read_text(encoding="utf-8")
                except OSError:
                    raise ResourceError(f"example {example} is not installed") from None

            read_example.__name__ = "example_" + example.replace(".", "_")
            mcp.resource(f"tapas://examples/{example}", name=f"example {example}", mime_type="text/x-python",
                         description="a generic UP example (client-authored mode conventions)")(read_example)

        add()
