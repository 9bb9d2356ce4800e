"""Shared domains: publish a workspace's domain under a name, start workspaces from it, and let the
fixes found in one workspace flow back to the shared domain, checked.

* :func:`publish_domain` stores the workspace's domain (UP code, or PDDL) as version 1 of a name and
  links the workspace to it.
* :func:`new_workspace` is the one way a tool creates a workspace from ``domain_ref`` (``"name"``:
  the head, the newest accepted version; ``"name@N"``): the version's domain is copied into the new
  workspace's domain artifact (with the tool's own first artifacts, in one transaction) and the
  workspace records which version it started from.
* :func:`domain_changed` is called by the two places that commit a domain (``authoring.submit_stage``
  for UP code, whoever writes it: the client, an adaptation, the solver-debugger; and
  ``planning_ops`` for PDDL): in a workspace started from a shared domain, the change is proposed as
  the next version under ``settings.domain_updates`` (``TAPAS_DOMAIN_UPDATES``): ``propose`` lists it
  for :func:`accept_domain_update` / :func:`reject_domain_update`, ``auto`` applies it when the
  checks pass, ``off`` does nothing (and says so).
* The checks (:func:`check_users`): every other workspace on the name that has a solved plan has that
  plan re-validated with the new domain and its own initial state and goal; a plan that breaks is
  re-solved (at most :data:`RESOLVE_TIMEOUT_S`); when that fails too, the change is rejected naming
  the workspace. When an LLM is configured and the domain has a description, the Domain
  Generator's critic reviews the change against it (σ < τ rejects); otherwise the result says the
  review was skipped.
* A change based on a version that is no longer the head is a ``conflict`` naming the winner
  (checked again inside the store's write transaction, so two concurrent changes on version 1
  end with one version 2).
"""

from __future__ import annotations

import logging
import re
from typing import Any

from tapas_mcp.agents.critic import Critic
from tapas_mcp.agents.generators import GENERATORS
from tapas_mcp.agents.session import AgentSession
from tapas_mcp.errors import Conflict, InvalidInput, NotFound, TapasError
from tapas_mcp.llm import LLMError
from tapas_mcp.ops.agent_state import WorkspaceReader, load_memory
from tapas_mcp.ops.models import DomainUpdate, PlanCheck
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning import api
from tapas_mcp.results import CodePart
from tapas_mcp.workspaces import DOMAIN_NAME_RE, unified_diff

__all__ = ["RESOLVE_TIMEOUT_S", "parse_ref", "resolve", "publish_domain", "new_workspace",
           "domain_changed", "check_users", "accept_domain_update", "reject_domain_update"]

log = logging.getLogger(__name__)

#: a re-validated plan that breaks is re-solved within this many seconds (at most the planner timeout)
RESOLVE_TIMEOUT_S = 30.0
#: a shared domain's name (the store's own pattern), optionally ``@version``
_REF_RE = re.compile(rf"({DOMAIN_NAME_RE.pattern})(?:@([1-9][0-9]{{0,8}}))?")
AUTHOR = "shared_domain"


def parse_ref(ref: object) -> tuple[str, int | None]:
    """``"name"`` -> ``(name, None)``; ``"name@N"`` -> ``(name, N)``; anything else is InvalidInput."""
    m = _REF_RE.fullmatch(ref) if isinstance(ref, str) else None
    if m is None:
        shown = repr(ref) if len(repr(ref)) <= 80 else repr(ref)[:77] + "..."
        raise InvalidInput(f"malformed domain_ref {shown}",
                           hint="a shared domain's name ('barman') or name@version ('barman@2'); the resource "
                                "tapas://domains lists them", details={"field": "domain_ref"})
    return m.group(1), (int(m.group(2)) if m.group(2) else None)


def resolve(rt: Runtime, ref: str, kind: str | None = None):
    """The accepted :class:`~tapas_mcp.workspaces.SharedDomainVersion` ``ref`` names (with its text);
    an unknown name or version is ``not_found`` listing the known names or versions. ``kind``: the
    artifact the caller needs ('domain' for UP code, 'domain_pddl'); the other kind is refused."""
    name, version = parse_ref(ref)
    shared = rt.store.domain_version(name, version, accepted_only=True)
    if kind is not None and shared.kind != kind:
        use = "load_pddl or solve (with problem_pddl)" if shared.kind == "domain_pddl" else \
            "generate_initial_state or plan_task"
        raise InvalidInput(f"shared domain {shared.name}@{shared.version} is {shared.kind.replace('_', ' ')}, not "
                           f"{kind.replace('_', ' ')}", hint=f"start from it with {use}",
                           details={"domain_ref": ref, "kind": shared.kind})
    return shared


def _domain_artifact(rt: Runtime, ws: str):
    cur = rt.store.current(ws)
    art = cur.get("domain") or cur.get("domain_pddl")
    if art is None:
        raise NotFound(f"workspace {ws} has no domain to publish",
                       hint="write it first (generate_domain, or load_pddl)", details={"workspace_id": ws})
    return art


def _description(rt: Runtime, ws: str) -> str:
    """The domain's natural-language description the agents keep for ``ws`` ('' when none)."""
    try:
        return str(load_memory(rt, ws).descriptions.get("domain") or "")
    except (TapasError, ValueError):  # an unreadable agents' state: no description
        return ""


def publish_domain(rt: Runtime, workspace: str, name: str, reason: str | None = None) -> DomainUpdate:
    """Store ``workspace``'s current domain as version 1 of ``name`` and put the workspace on it."""
    art = _domain_artifact(rt, workspace)
    desc = _description(rt, workspace)
    v = rt.store.add_domain_version(name, art.kind, art.text, author="client", reason=reason or "published",
                                    description=desc, origin_workspace=workspace, origin_version=art.version)
    rt.store.relink_domain(workspace, name, v.version)
    kept = "with" if desc else "without"
    return DomainUpdate(
        name=name, outcome="published", version=v.version,
        message=f"{name}@1 ({art.kind.replace('_', ' ')} of workspace {workspace}, {kept} a description; resource "
                f"tapas://domains/{name}): start other tasks from it with domain_ref {name!r}; their accepted domain "
                f"changes become its next versions (TAPAS_DOMAIN_UPDATES={rt.settings.domain_updates})")


def new_workspace(rt: Runtime, domain_ref: str, artifacts: list[tuple[str, str, str, str]] | None = None,
                  title: str | None = None, *, kind: str = "domain"):
    """Create a workspace whose domain is the shared version ``domain_ref`` names, with the first
    ``artifacts`` ``(kind, text, author, reason)`` of the calling tool, in one transaction; returns
    ``(info, versions, shared version)``. ``kind``: the artifact the caller needs ('domain' for UP
    code, 'domain_pddl' for PDDL); a shared domain of the other kind is refused."""
    shared = resolve(rt, domain_ref, kind)
    first = (kind, shared.text, AUTHOR, f"copied from shared domain {shared.name}@{shared.version}")
    info, arts = rt.store.create_with([first, *(artifacts or [])], title, domain_ref=(shared.name, shared.version))
    return info, arts, shared


# ------------------------------------------------------------------------------------ the checks


def _solved_plan(rt: Runtime, ws: str):
    return next((p for p in rt.store.plans(ws, limit=20) if p.status == "solved" and p.result.plan), None)


async def _model_with(rt: Runtime, ws: str, kind: str, text: str) -> tuple[str, str] | str:
    """``(domain PDDL, problem PDDL)`` of ``ws``'s own problem on the domain ``text``, or why not."""
    cur = rt.store.current(ws)
    if kind == "domain_pddl":
        if "problem_pddl" not in cur:
            return "it has no problem PDDL"
        return text, cur["problem_pddl"].text
    if "initial_state" not in cur or "goal" not in cur:
        return "it has no initial state or goal"
    parts = [CodePart(stage="domain", code=text), CodePart(stage="initial_state", code=cur["initial_state"].text),
             CodePart(stage="goal", code=cur["goal"].text)]
    build = await api.build_model(rt.pool, rt.settings, parts, "goal")
    if not build.ok:
        first = build.issues[0].message if build.issues else "unknown error"
        return f"its initial state and goal no longer build on the new domain: {first[:300]}"
    return build.domain_pddl or "", build.problem_pddl or ""


async def _check_one(rt: Runtime, ws: str, kind: str, text: str, plan) -> PlanCheck:
    steps = plan.result.plan
    try:
        model = await _model_with(rt, ws, kind, text)
        if isinstance(model, str):
            return PlanCheck(workspace=ws, outcome="breaks", detail=model)
        d, p = model
        val = await api.validate_pddl(rt.pool, rt.settings, d, p, steps)
        if val.valid:
            return PlanCheck(workspace=ws, outcome="valid", detail=f"plan {plan.id} ({len(steps)} steps) stays valid")
        timeout = min(RESOLVE_TIMEOUT_S, rt.settings.planner_timeout_s)
        res = await api.solve_pddl(rt.pool, rt.settings, d, p, timeout_s=timeout)
    except TapasError as exc:
        return PlanCheck(workspace=ws, outcome="breaks", detail=f"{exc.code}: {exc.message[:300]}")
    why = f"plan {plan.id} ({len(steps)} steps) fails on the new domain ({(val.reason or 'invalid')[:200]})"
    if res.status == "solved" and (res.validation is None or res.validation.valid):
        return PlanCheck(workspace=ws, outcome="re_solved",
                         detail=f"{why}; re-solved: {len(res.plan)} steps by {res.planner or 'the planner'}")
    return PlanCheck(workspace=ws, outcome="breaks", detail=f"{why}; re-solving ended {res.status} "
                                                            f"(within {timeout:g} s)")


async def check_users(rt: Runtime, name: str, kind: str, text: str, *, exclude: str | None = None
                      ) -> tuple[list[PlanCheck], PlanCheck | None]:
    """Re-validate the solved plan of every workspace on ``name`` (but ``exclude``) with the domain
    ``text``; ``(checks, the first that breaks or None)`` (stops at the first that breaks)."""
    checks: list[PlanCheck] = []
    for ws, _ in rt.store.domain_users(name):
        if ws == exclude:
            continue
        plan = _solved_plan(rt, ws)
        if plan is None:
            continue
        check = await _check_one(rt, ws, kind, text, plan)
        checks.append(check)
        if check.outcome == "breaks":
            return checks, check
    return checks, None


async def _review(rt: Runtime, ws: str, name: str, description: str, text: str, diff: str,
                  services: Any = None) -> tuple[str, bool]:
    """The Domain Generator's critic on the change: ``(what it said or why it was skipped, passes)``."""
    services = services or rt.llm
    options = getattr(services, "options", None) or rt.llm.options
    if not services.configured:
        return "skipped: no LLM is configured", True
    if not description.strip():
        return "skipped: the shared domain has no natural-language description to review against", True
    session = AgentSession(WorkspaceReader(rt, ws), lambda agent: services.backend(agent), options,
                           agents=GENERATORS, memory=load_memory(rt, ws))
    context = (f"This is a change to the shared domain {name!r}, used by other tasks. Judge whether the changed "
               f"domain still models the description correctly. The change:\n{diff[:6000]}")
    try:
        verdict = await Critic(session).review(author="domain_generator", stage="domain", task=description,
                                               code=text, context=context)
    except LLMError as exc:
        return f"skipped: the critic failed ({exc.code}: {exc.message[:200]})", True
    tau = options.tau
    ok = verdict.score >= tau
    return f"critic σ={verdict.score:.2f} ({'≥' if ok else '<'} τ={tau:g}): {verdict.feedback[:600]}", ok


def _summary(checks: list[PlanCheck]) -> str:
    if not checks:
        return "no other workspace on it has a solved plan"
    re_solved = sum(c.outcome == "re_solved" for c in checks)
    return f"{len(checks)} plan(s) re-validated" + (f" ({re_solved} re-solved)" if re_solved else "")


async def domain_changed(rt: Runtime, ws: str, art, *, services: Any = None) -> DomainUpdate | None:
    """The shared domain's side of an accepted domain commit ``art`` in ``ws`` (None: ``ws`` did not
    start from a shared domain, or nothing changed). The commit stands whatever happens here: an
    error is reported as outcome ``failed``. ``services``: whose LLM the critic's review uses (an
    agents' call passes its own, so the review counts in its usage; default ``rt.llm``)."""
    try:
        return await _domain_changed(rt, ws, art, services)
    except TapasError as exc:
        log.warning("shared-domain update of workspace %s failed: %s", ws, exc)
        link = rt.store.domain_link(ws)
        return DomainUpdate(name=link.name if link else "?", outcome="failed", base_version=link.version if link else None,
                            message=f"{exc.code}: {exc.message[:300]}; the change stays in workspace {ws}")


async def _domain_changed(rt: Runtime, ws: str, art, services: Any) -> DomainUpdate | None:
    if art is None or getattr(art, "unchanged", False):
        return None
    link = rt.store.domain_link(ws)
    if link is None:
        return None
    name, base, policy = link.name, link.version, rt.settings.domain_updates
    if policy == "off":
        return DomainUpdate(name=name, outcome="off", base_version=base,
                            message=f"TAPAS_DOMAIN_UPDATES=off: the change stays in workspace {ws}; "
                                    f"{name}@{base} is unchanged")
    head = rt.store.domain_version(name)
    if head.text == art.text:
        return None
    if head.version != base:
        by = f" from workspace {head.origin_workspace}" if head.origin_workspace else ""
        return DomainUpdate(name=name, outcome="conflict", version=head.version, base_version=base,
                            message=f"workspace {ws} is on {name}@{base}, but {name}@{head.version}{by} is the head "
                                    "now: the change is not proposed; start a workspace from the head and make it "
                                    "there")
    checks, broken = await check_users(rt, name, art.kind, art.text, exclude=ws)
    description = _description(rt, ws) or head.description
    diff = unified_diff(head.text, art.text, f"{name} v{base}", f"{name} (proposed)")
    review, reviewed_ok = await _review(rt, ws, name, description, art.text, diff, services)
    report = {"plans": [c.model_dump() for c in checks], "review": review, "summary": _summary(checks)}
    common = dict(author=art.author if art.author != AUTHOR else "client", reason=art.reason[:4000],
                  description=description, base_version=base, origin_workspace=ws, origin_version=art.version,
                  checks=report)
    if broken is not None or not reviewed_ok:
        why = (f"workspace {broken.workspace}'s plan breaks: {broken.detail}" if broken is not None
               else f"the critic's review: {review}")
        v = rt.store.add_domain_version(name, art.kind, art.text, status="rejected", status_reason=why, **common)
        return DomainUpdate(name=name, outcome="rejected", version=v.version, base_version=base, checked=checks,
                            review=review, message=f"{name}@{v.version} rejected because {why}; the change stays "
                                                   f"in workspace {ws} only")
    try:
        v = rt.store.add_domain_version(name, art.kind, art.text, status="accepted" if policy == "auto" else "proposed",
                                        **common)
    except Conflict as exc:
        win = (exc.details or {}).get("winner") or {}
        return DomainUpdate(name=name, outcome="conflict", version=win.get("version"), base_version=base,
                            checked=checks, review=review, message=exc.message)
    if policy == "auto":
        return DomainUpdate(name=name, outcome="applied", version=v.version, base_version=base, checked=checks,
                            review=review, message=f"{name}@{v.version} is the head now (from workspace {ws}); "
                                                   f"{_summary(checks)}")
    return DomainUpdate(name=name, outcome="proposed", version=v.version, base_version=base, checked=checks,
                        review=review, message=f"proposed as {name}@{v.version} ({_summary(checks)}): accept it "
                                               f"with accept_domain_update")


async def accept_domain_update(rt: Runtime, name: str, version: int) -> DomainUpdate:
    """Accept the proposed ``name@version``: the plans of the workspaces on it are re-validated
    again (more may exist than when it was proposed); one that breaks rejects it."""
    v = rt.store.domain_version(name, version)
    if v.status != "proposed":
        raise Conflict(f"{name}@{version} is {v.status}, not proposed", details={"name": name, "status": v.status})
    checks, broken = await check_users(rt, name, v.kind, v.text, exclude=v.origin_workspace)
    report = {"accept_plans": [c.model_dump() for c in checks], "accept_summary": _summary(checks)}
    review = str(v.checks.get("review", ""))
    if broken is not None:
        why = f"workspace {broken.workspace}'s plan breaks: {broken.detail}"
        rt.store.decide_domain_version(name, version, accept=False, reason=why, checks=report)
        return DomainUpdate(name=name, outcome="rejected", version=version, base_version=v.base_version,
                            checked=checks, review=review, message=f"{name}@{version} rejected because {why}")
    try:
        rt.store.decide_domain_version(name, version, accept=True, reason="accepted by the client", checks=report)
    except Conflict as exc:
        win = (exc.details or {}).get("winner") or {}
        return DomainUpdate(name=name, outcome="conflict", version=win.get("version"), base_version=v.base_version,
                            checked=checks, review=review, message=exc.message)
    return DomainUpdate(name=name, outcome="applied", version=version, base_version=v.base_version, checked=checks,
                        review=review, message=f"{name}@{version} is the head now; {_summary(checks)}")


def reject_domain_update(rt: Runtime, name: str, version: int, reason: str | None = None) -> DomainUpdate:
    """Reject the proposed ``name@version`` (it stays listed, with the reason)."""
    why = reason or "rejected by the client"
    v = rt.store.decide_domain_version(name, version, accept=False, reason=why)
    return DomainUpdate(name=name, outcome="rejected", version=version, base_version=v.base_version,
                        review=str(v.checks.get("review", "")), message=f"{name}@{version} rejected: {why}")
