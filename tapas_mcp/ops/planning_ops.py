"""Operations on planning models: load PDDL, solve, validate, inspect a workspace."""

from __future__ import annotations

import time

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.ops import domain_ops
from tapas_mcp.ops.authoring import snapshot
from tapas_mcp.ops.models import PDDLLoadResult, SolveOutcome, ValidateOutcome, WorkspaceView
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.workspace_ops import undo_if_failed
from tapas_mcp.planning import api, planners, portfolio
from tapas_mcp.results import STAGES, ModelBuild, PlanStep

__all__ = ["load_pddl", "solve", "validate", "view", "model_pddl", "PlanStepIn", "RESOURCE_NAMES", "PLANNER_CHOICES",
           "PLANNER_HELP"]

#: the values of ``solve``'s ``planner`` argument (the planner table's names) and their description
PLANNER_CHOICES: tuple[str, ...] = ("auto", *planners.NAMES)
PLANNER_HELP = "planner; " + portfolio.describe_auto()

RESOURCE_NAMES = ("domain.py", "initial_state.py", "goal.py", "domain.pddl", "problem.pddl", "plan", "instructions",
                  "storyboard.png", "history", "calls")


class PlanStepIn(BaseModel):
    """A step of a solve result's plan."""

    model_config = ConfigDict(extra="forbid")

    action: str = Field(description="action name", max_length=500)
    args: list[str] = Field(default_factory=list, description="object names", max_length=100)
    index: int | None = Field(default=None, description="ignored (list order counts)", ge=0)


def _plan_input(plan: str | list) -> str | list[PlanStep]:
    """The plan as text (one action per line) or as steps: strings in a list are plan lines, step
    objects (``{"action", "args"}``, e.g. the ``plan`` of a ``solve`` result) are steps."""
    if isinstance(plan, str):
        return plan
    if not isinstance(plan, (list, tuple)):
        raise InvalidInput("plan must be text (one action per line) or a list of steps",
                           hint="pass the `plan` list of a solve result, or lines like '(move a b)'")
    items = [PlanStepIn.model_validate(s) if isinstance(s, dict) else s for s in plan]
    if all(isinstance(s, (PlanStepIn, PlanStep)) for s in items):
        return [PlanStep(index=i, action=s.action, args=list(s.args)) for i, s in enumerate(items)]
    lines = []
    for s in items:
        if isinstance(s, str):
            if "\n" in s.strip():
                raise InvalidInput("a plan list holds one step per item; a string item contains several lines",
                                   hint="split it into one item per action, or pass the whole plan as one text")
            lines.append(s)
        elif isinstance(s, (PlanStepIn, PlanStep)):
            lines.append("(" + " ".join([s.action, *s.args]) + ")")
        else:
            raise InvalidInput(f"a plan step must be a string or an object with action and args, not {type(s).__name__}")
    return "\n".join(lines)


def _shared_pddl(rt: Runtime, domain: str | None, domain_ref: str | None, workspace: str | None) -> str | None:
    """The PDDL domain ``domain_ref`` names (None without a ref); a ref needs a new workspace and no
    domain text of its own."""
    if domain_ref is None:
        return domain
    if workspace is not None or domain is not None:
        raise InvalidInput("domain_ref starts a new workspace from a shared PDDL domain: omit "
                           + ("`workspace`" if workspace is not None else "the domain PDDL"),
                           details={"field": "domain_ref"})
    return domain_ops.resolve(rt, domain_ref, "domain_pddl").text


async def load_pddl(rt: Runtime, domain: str | None, problem: str | None = None, *, workspace: str | None = None,
                    reason: str | None = None, title: str | None = None,
                    domain_ref: str | None = None) -> PDDLLoadResult:
    domain = _shared_pddl(rt, domain, domain_ref, workspace)
    if not isinstance(domain, str) or not domain.strip():
        raise InvalidInput("the domain PDDL is empty", hint="send the text of a (define (domain ...)) file")
    started = time.perf_counter()
    if workspace is not None:
        rt.store.get(workspace)
    parsed = await api.parse_pddl(rt.pool, rt.settings, domain, problem)  # raises PDDLError before any write
    texts = [("domain_pddl", domain, reason or "PDDL domain loaded")]
    if problem is not None:
        texts.append(("problem_pddl", problem, reason or "PDDL problem loaded"))
    info, created, arts, shared = await _store_texts(rt, workspace, title, texts, domain_ref)
    d, p = arts[0], (arts[1] if problem is not None else None)
    return PDDLLoadResult(
        workspace=info.id, created_workspace=created, summary=parsed["summary"], domain_version=d.version,
        problem_version=p.version if p else None, notes=list(parsed.get("notes") or []), shared_domain=shared,
        elapsed_s=time.perf_counter() - started,
    )


async def _store_texts(rt: Runtime, workspace: str | None, title: str | None, texts: list[tuple[str, str, str]],
                       domain_ref: str | None = None):
    """``(info, created, versions, shared-domain update)``: the PDDL ``texts`` ``(kind, text,
    reason)`` committed to ``workspace``, or to a new workspace created with them in one
    transaction (nothing is left behind when one of them is refused; with ``domain_ref`` its domain
    is that shared version's). A domain change in a workspace started from a shared domain goes to
    :func:`tapas_mcp.ops.domain_ops.domain_changed` once every text is committed."""
    if workspace is None and domain_ref is not None:
        rest = [(k, t, "client", r) for k, t, r in texts if k != "domain_pddl"]
        info, arts, _ = domain_ops.new_workspace(rt, domain_ref, rest, title, kind="domain_pddl")
        return info, True, arts, None
    if workspace is None:
        info, arts = rt.store.create_with([(k, t, "client", r) for k, t, r in texts], title)
        return info, True, arts, None
    info, _ = rt.store.ensure(workspace, title)
    arts = [rt.store.commit(workspace, k, t, author="client", reason=r) for k, t, r in texts]
    shared = await domain_ops.domain_changed(rt, workspace, next((a for a in arts if a.kind == "domain_pddl"), None))
    return info, False, arts, shared


async def _code_model(rt: Runtime, ws: str) -> tuple[ModelBuild, dict[str, int]]:
    parts, versions = snapshot(rt, ws)  # code and versions of one moment
    missing = [s for s in STAGES if s not in parts]
    if missing:
        raise NotFound(
            f"workspace {ws} has no {missing[0]} code yet",
            hint=f"submit it with generate_{missing[0]}, or solve PDDL text directly",
        )
    src = {s: versions[s] for s in STAGES}
    latest = rt.store.latest_build(ws)
    if latest is not None and latest.sources == src and latest.build.get("stage") == "goal" and latest.build.get("ok"):
        return ModelBuild.model_validate(latest.build), src
    build = await api.build_model(rt.pool, rt.settings, [parts[s] for s in STAGES], "goal")
    if build.ok:
        rt.store.record_build(ws, build.model_dump(mode="json"), src)
    return build, src


async def model_pddl(rt: Runtime, ws: str) -> tuple[str, str, str, dict[str, int]]:
    """(source, domain PDDL, problem PDDL, source versions) of a workspace's current model."""
    versions = rt.store.current_versions(ws)
    if "domain" in versions:
        build, src = await _code_model(rt, ws)
        if not build.ok:
            first = build.issues[0] if build.issues else None
            raise InvalidInput(
                f"the workspace's model does not build: {first.message if first else 'unknown error'}",
                hint="fix the code with generate_domain / generate_initial_state / generate_goal",
                details={"issues": [i.model_dump(mode='json') for i in build.issues[:10]]},
            )
        return "code", build.domain_pddl or "", build.problem_pddl or "", src
    if "domain_pddl" in versions and "problem_pddl" in versions:
        d = rt.store.artifact(ws, "domain_pddl")
        p = rt.store.artifact(ws, "problem_pddl")
        return "pddl", d.text, p.text, {"domain_pddl": d.version, "problem_pddl": p.version}
    raise NotFound(
        f"workspace {ws} has no complete model",
        hint="load PDDL (load_pddl or solve with domain_pddl+problem_pddl) or submit domain, initial state and goal code",
    )


async def solve(rt: Runtime, *, workspace: str | None = None, domain_pddl: str | None = None,
                problem_pddl: str | None = None, planner: str = "auto", timeout_s: float | None = None,
                title: str | None = None, domain_ref: str | None = None) -> SolveOutcome:
    domain_pddl = _shared_pddl(rt, domain_pddl, domain_ref, workspace)
    if (domain_pddl is None) != (problem_pddl is None):
        raise InvalidInput("give both domain_pddl and problem_pddl, or neither (to solve the workspace's model)")
    if timeout_s is not None and not (0 < timeout_s <= 3600):
        raise InvalidInput(f"timeout_s must be in (0, 3600], got {timeout_s}")
    if domain_pddl is not None:
        # PDDL given here: solve first (the planner job parses it; bad PDDL raises before anything is
        # written), then store the texts and the plan. One sandbox job instead of parse + solve.
        if not domain_pddl.strip() or not problem_pddl.strip():
            raise InvalidInput("domain_pddl and problem_pddl must not be empty")
        if workspace is not None:
            rt.store.get(workspace)
        result = await api.solve_pddl(rt.pool, rt.settings, domain_pddl, problem_pddl, planner=planner,
                                      timeout_s=timeout_s)
        if workspace is None and result.status != "solved":  # no plan: no new workspace (workspace: null)
            return SolveOutcome(workspace=None, created_workspace=False, source="pddl", result=result)
        info, created, (d, p), shared = await _store_texts(rt, workspace, title, [
            ("domain_pddl", domain_pddl, "PDDL domain given to solve"),
            ("problem_pddl", problem_pddl, "PDDL problem given to solve")], domain_ref)
        src = {"domain_pddl": d.version, "problem_pddl": p.version}
        with undo_if_failed(rt, info.id, created):
            plan_id = rt.store.record_plan(info.id, result.model_dump(mode="json"), src, origin="pddl")
        return SolveOutcome(workspace=info.id, created_workspace=created, source="pddl", source_versions=src,
                            result=result, plan_id=plan_id, shared_domain=shared)
    if workspace is None:
        raise InvalidInput("nothing to solve", hint="pass a workspace id, or domain_pddl and problem_pddl")
    rt.store.get(workspace)
    if title is not None:
        rt.store.ensure(workspace, title)
    source, d, p, src = await model_pddl(rt, workspace)
    result = await api.solve_pddl(rt.pool, rt.settings, d, p, planner=planner, timeout_s=timeout_s)
    plan_id = rt.store.record_plan(workspace, result.model_dump(mode="json"), src, origin=source)
    return SolveOutcome(workspace=workspace, created_workspace=False, source=source, source_versions=src,
                        result=result, plan_id=plan_id)


async def validate(rt: Runtime, plan: str | list, *, workspace: str | None = None,
                   domain_pddl: str | None = None, problem_pddl: str | None = None) -> ValidateOutcome:
    """Validate ``plan``: text, or a list of steps (``solve``'s ``plan``) and/or plan lines."""
    plan = _plan_input(plan)
    if domain_pddl is not None and problem_pddl is not None:
        d, p = domain_pddl, problem_pddl
    elif workspace is not None:
        rt.store.get(workspace)
        _, d, p, _ = await model_pddl(rt, workspace)
    else:
        raise InvalidInput("give a workspace, or domain_pddl and problem_pddl, to validate against")
    result = await api.validate_pddl(rt.pool, rt.settings, d, p, plan)
    return ValidateOutcome(workspace=workspace, result=result)


def view(rt: Runtime, workspace: str) -> WorkspaceView:
    info = rt.store.get(workspace)
    versions = rt.store.current_versions(workspace)
    latest = rt.store.latest_build(workspace)
    complete = all(s in versions for s in STAGES) and bool(
        latest and latest.build.get("ok") and latest.build.get("stage") == "goal"
        and latest.sources == {s: versions[s] for s in STAGES}
    ) or ("domain_pddl" in versions and "problem_pddl" in versions and "domain" not in versions)
    plan = rt.store.latest_plan(workspace)
    base = f"tapas://workspaces/{workspace}/"
    return WorkspaceView(
        workspace=workspace, title=info.title, created_at=info.created_at, updated_at=info.updated_at,
        versions=versions, has_complete_model=complete,
        last_plan_status=(plan.result.status if plan else None),
        resources=[base + n for n in readable_resources(rt, workspace, versions, latest, plan)],
    )


def readable_resources(rt: Runtime, workspace: str, versions: dict[str, int] | None = None, latest=None,
                       plan=None) -> list[str]:
    """The names of :data:`RESOURCE_NAMES` that can be read for ``workspace`` now (a PDDL
    workspace has no ``domain.py``; the PDDL of a code workspace exists once its code built; the
    ``instructions`` once the latest plan is a solution with steps, from the template until
    translate_plan cached a translation; the ``storyboard.png`` once execute_plan saved one)."""
    versions = rt.store.current_versions(workspace) if versions is None else versions
    latest = rt.store.latest_build(workspace) if latest is None else latest
    plan = rt.store.latest_plan(workspace) if plan is None else plan
    names = [f"{s}.py" for s in STAGES if s in versions]
    if "domain" in versions:
        build = latest.build if latest is not None else {}
        names += [f"{k}.pddl" for k in ("domain", "problem") if build.get(f"{k}_pddl")]
    else:
        names += [f"{k}.pddl" for k in ("domain", "problem") if f"{k}_pddl" in versions]
    if plan is not None:
        names.append("plan")
        if plan.result.status == "solved" and plan.result.plan:
            names.append("instructions")
    from tapas_mcp.ops.storyboard import storyboard_path  # lazy: storyboard loads numpy (~150 ms)

    if storyboard_path(rt, workspace).is_file():
        names.append("storyboard.png")
    return names + ["history", "calls"]
