"""Client-authored mode: the client writes UP code for a stage; the server runs every check.

Flow of :func:`submit_stage` (nothing is committed unless the stage's code passes, and a first
submission without a workspace creates one only when it passes):

1. size cap and AST gate on the new code (LLM-readable issues, no process started);
2. sandboxed build of the earlier stages' current versions + the new code;
3. on success, commit the new version (author, reason, diff) and record the build;
4. re-check the later stages that already exist against the new version ("downstream"), so the
   caller learns at once that, e.g., the goal must be regenerated after a domain change.
"""

from __future__ import annotations

import time

from tapas_mcp.errors import Conflict, InvalidInput
from tapas_mcp.ops import domain_ops
from tapas_mcp.ops.models import AuthoringResult, DownstreamCheck, NextCall
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.workspace_ops import undo_if_failed
from tapas_mcp.planning import api
from tapas_mcp.results import STAGES, CodePart, Stage

__all__ = ["submit_stage", "current_parts", "snapshot"]


def snapshot(rt: Runtime, workspace: str) -> tuple[dict[str, CodePart], dict[str, int]]:
    """The current code parts and their versions, read in one transaction."""
    cur = rt.store.current(workspace)
    parts = {s: CodePart(stage=s, code=cur[s].text) for s in STAGES if s in cur}
    return parts, {s: cur[s].version for s in parts}


def current_parts(rt: Runtime, workspace: str) -> dict[str, CodePart]:
    return snapshot(rt, workspace)[0]


#: rebuilds when an upstream stage changed between the build and the commit
MAX_COMMIT_ATTEMPTS = 3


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
    domain_ref: str | None = None,
    services=None,
) -> AuthoringResult:
    """Check ``code`` against the current upstream stages and commit it (see the module docstring).

    The commit is conditional on the upstream versions the build used; when one moved meanwhile
    (a concurrent commit) the code is rebuilt against the new upstream, up to
    ``MAX_COMMIT_ATTEMPTS`` times, then a ``conflict`` error is raised.

    ``domain_ref`` (no ``workspace``): the new workspace starts from that shared domain (its domain
    is copied in, see :func:`tapas_mcp.ops.domain_ops.new_workspace`). An accepted domain change in
    a workspace started from a shared domain goes to :func:`~tapas_mcp.ops.domain_ops.domain_changed`
    (the result's ``shared_domain``; ``services``: the LLM services of its review, default ``rt.llm``).
    """
    if stage not in STAGES:
        raise InvalidInput(f"unknown stage {stage!r}", hint="one of: domain, initial_state, goal")
    if not isinstance(code, str) or not code.strip():
        raise InvalidInput(f"the {stage} code is empty", hint="send UP Python code (see resource tapas://examples/domain.py)")
    started = time.perf_counter()
    idx = STAGES.index(stage)
    parts = current_parts(rt, workspace) if workspace is not None else {}
    if domain_ref is not None:
        if workspace is not None or stage == "domain":
            raise InvalidInput("domain_ref starts a new workspace from a shared domain: " +
                               ("omit `workspace`" if workspace is not None else
                                "submit its initial state (generate_initial_state) with it, not a domain"),
                               details={"field": "domain_ref"})
        shared = domain_ops.resolve(rt, domain_ref, "domain")
        domain_ref = f"{shared.name}@{shared.version}"  # the version that is built is the one stored
        parts = {"domain": CodePart(stage="domain", code=shared.text)}
    missing = [s for s in STAGES[:idx] if s not in parts]
    if missing:  # refused before anything is created: a goal without a domain has nothing to run in
        if workspace is not None:
            rt.store.get(workspace)  # an unknown id is not_found, not "missing domain"
        where = f"workspace {workspace} has" if workspace is not None else "a new workspace would have"
        raise InvalidInput(
            f"the {stage} code runs after the {' and '.join(missing)} code, and {where} none",
            hint=f"first submit the {missing[0]} code with generate_{missing[0]}, then pass its `workspace` here",
            details={"missing": missing},
        )
    reason = reason or f"{stage} code submitted by the client"
    ws, created = workspace, False
    if ws is not None:
        rt.store.ensure(ws, title)
    elif base_version:
        raise Conflict(f"a new workspace has no {stage} version yet, not {base_version}",
                       hint="omit base_version for the first submission", details={"base_version": base_version})
    for attempt in range(1, MAX_COMMIT_ATTEMPTS + 1):
        parts, versions = snapshot(rt, ws) if ws is not None else (parts, {})  # code and versions of one moment
        parts[stage] = CodePart(stage=stage, code=code)
        ordered = [parts[s] for s in STAGES if s in parts]
        build = await api.build_model(rt.pool, rt.settings, ordered, stage)
        if not build.ok:  # a rejected first submission creates no workspace (workspace: null)
            return AuthoringResult(
                workspace=ws, created_workspace=False, stage=stage, mode="client_code", accepted=False,
                version=versions.get(stage), issues=build.issues, sandbox=build.sandbox,
                elapsed_s=time.perf_counter() - started,
                next_step=f"fix the issues and submit the {stage} code again"
                          + ("" if ws is not None else " (no workspace was created)"),
            )
        if ws is None:  # accepted: the workspace and its first version in one transaction
            if domain_ref is not None:
                info, (_, art), _ = domain_ops.new_workspace(rt, domain_ref, [(stage, code, author, reason)], title)
                versions = {"domain": 1}
            else:
                info, (art,) = rt.store.create_with([(stage, code, author, reason)], title)
            ws, created = info.id, True
            break
        upstream = {s: versions[s] for s in STAGES[:idx]}
        try:
            art = rt.store.commit(ws, stage, code, author=author, reason=reason, base_version=base_version,
                                  requires=upstream)
        except Conflict as exc:
            if "requires" not in (exc.details or {}) or attempt == MAX_COMMIT_ATTEMPTS:
                raise
            continue  # an upstream stage changed while we built: rebuild against it
        break
    versions = {**versions, stage: art.version}
    built = {s: versions[s] for s in STAGES[: idx + 1]}
    with undo_if_failed(rt, ws, created):
        rt.store.record_build(ws, build.model_dump(mode="json"), built)
    shared = await domain_ops.domain_changed(rt, ws, art, services=services) if stage == "domain" else None
    downstream: list[DownstreamCheck] = []
    last_ok = build
    for later in STAGES[idx + 1 :]:
        if later not in parts:
            break
        later_build = await api.build_model(rt.pool, rt.settings, ordered, later)
        downstream.append(DownstreamCheck(stage=later, ok=later_build.ok, issues=later_build.issues))
        if not later_build.ok:
            break
        last_ok = later_build
        built[later] = versions[later]
        rt.store.record_build(ws, later_build.model_dump(mode="json"), dict(built))
    failing = next((d for d in downstream if not d.ok), None)
    if failing is not None:  # the server names the tools (server/next_step.py)
        nxt = NextCall(call="fix_downstream", stage=failing.stage, after=stage)
    else:
        nxt = NextCall(call="write", stage=downstream[-1].stage if downstream else stage)
    return AuthoringResult(
        workspace=ws, created_workspace=created, stage=stage, mode="client_code", accepted=True,
        version=art.version, unchanged=art.unchanged, diff=art.diff or None,
        issues=build.issues,  # warnings only (e.g. "all goals already hold in the initial state")
        summary=last_ok.summary, downstream=downstream, sandbox=build.sandbox,
        shared_domain=shared, elapsed_s=time.perf_counter() - started,
    ).pointing(nxt)
