"""Client-authored mode: the client writes UP code for a stage; the server runs every check.

Flow of :func:`submit_stage` (nothing is committed unless the stage's code passes):

1. size cap and AST gate on the new code (LLM-readable issues, no process started);
2. sandboxed build of the earlier stages' current versions + the new code;
3. on success, commit the new version (author, reason, diff) and record the build;
4. re-check the later stages that already exist against the new version ("downstream"), so the
   caller learns at once that, e.g., the goal must be regenerated after a domain change.
"""

from __future__ import annotations

import time

from tapas_mcp.errors import InvalidInput
from tapas_mcp.ops.models import AuthoringResult, DownstreamCheck
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning import api
from tapas_mcp.results import CodePart, Stage

__all__ = ["submit_stage", "current_parts"]

_NEXT = {
    "domain": "write the initial state (objects and initial values) with generate_initial_state",
    "initial_state": "write the goal with generate_goal",
    "goal": "call solve to compute and validate a plan",
}


def current_parts(rt: Runtime, workspace: str) -> dict[str, CodePart]:
    parts: dict[str, CodePart] = {}
    for stage in api.STAGES:
        art = rt.store.artifact(workspace, stage)
        if art is not None:
            parts[stage] = CodePart(stage=stage, code=art.text)
    return parts


async def submit_stage(
    rt: Runtime,
    stage: Stage,
    code: str,
    *,
    workspace: str | None = None,
    reason: str | None = None,
    author: str = "client",
    base_version: int | None = None,
    title: str | None = None,
) -> AuthoringResult:
    if stage not in api.STAGES:
        raise InvalidInput(f"unknown stage {stage!r}", hint="one of: domain, initial_state, goal")
    if not isinstance(code, str) or not code.strip():
        raise InvalidInput(f"the {stage} code is empty", hint="send UP Python code (see resource tapas://examples/domain.py)")
    started = time.perf_counter()
    idx = api.STAGES.index(stage)
    parts = current_parts(rt, workspace) if workspace is not None else {}
    missing = [s for s in api.STAGES[:idx] if s not in parts]
    if missing:  # refused before anything is created: a goal without a domain has nothing to run in
        if workspace is not None:
            rt.store.get(workspace)  # an unknown id is not_found, not "missing domain"
        where = f"workspace {workspace} has" if workspace is not None else "a new workspace would have"
        raise InvalidInput(
            f"the {stage} code runs after the {' and '.join(missing)} code, and {where} none",
            hint=f"first submit the {missing[0]} code with generate_{missing[0]}, then pass its `workspace` here",
            details={"missing": missing},
        )
    info, created = rt.store.ensure(workspace, title)
    ws = info.id
    parts[stage] = CodePart(stage=stage, code=code)
    ordered = [parts[s] for s in api.STAGES if s in parts]
    build = await api.build_model(rt.pool, rt.settings, ordered, stage)
    if not build.ok:
        return AuthoringResult(
            workspace=ws, created_workspace=created, stage=stage, mode="client_code", accepted=False,
            version=(cur.version if (cur := rt.store.artifact(ws, stage)) else None),
            issues=build.issues, sandbox=build.sandbox, elapsed_s=time.perf_counter() - started,
            next_step=f"fix the issues and submit the {stage} code again",
        )
    art = rt.store.commit(
        ws, stage, code, author=author, reason=reason or f"{stage} code submitted by the client",
        base_version=base_version,
    )
    versions = rt.store.current_versions(ws)
    rt.store.record_build(ws, build.model_dump(mode="json"), {s: versions[s] for s in api.STAGES[: idx + 1] if s in versions})
    downstream: list[DownstreamCheck] = []
    last_ok = build
    for later in api.STAGES[idx + 1 :]:
        if later not in parts:
            break
        later_build = await api.build_model(rt.pool, rt.settings, ordered, later)
        downstream.append(DownstreamCheck(stage=later, ok=later_build.ok, issues=later_build.issues))
        if not later_build.ok:
            break
        last_ok = later_build
        rt.store.record_build(ws, later_build.model_dump(mode="json"),
                              {s: versions[s] for s in api.STAGES if s in versions})
    failing = next((d for d in downstream if not d.ok), None)
    if failing is not None:
        next_step = f"the {failing.stage} code no longer fits this {stage}: fix it with generate_{failing.stage}"
    elif downstream:
        next_step = _NEXT[downstream[-1].stage]
    else:
        next_step = _NEXT[stage]
    return AuthoringResult(
        workspace=ws, created_workspace=created, stage=stage, mode="client_code", accepted=True,
        version=art.version, unchanged=art.unchanged, diff=art.diff or None,
        issues=build.issues,  # warnings only (e.g. "all goals already hold in the initial state")
        summary=last_ok.summary, downstream=downstream, next_step=next_step, sandbox=build.sandbox,
        elapsed_s=time.perf_counter() - started,
    )
