"""``translate_plan``: a workspace's solved plan -> numbered natural-language instructions.

The plan is the workspace's latest recorded plan (or ``plan_id``); the action signatures come from
the model it was computed from (the latest build's summary for UP code, the domain PDDL text for
PDDL workspaces). With an LLM configured the ``translator`` agent writes the texts, else (or when
its reply is unusable, or it cannot be reached) the deterministic template does.

An LLM translation is cached per plan id in the workspace state (key ``translations``), so that
``execute_plan`` and repeated calls reuse it without another LLM call; a new plan gets a new
translation. Only the newest :data:`MAX_CACHED` translations are kept, within
:data:`CACHE_BUDGET_BYTES`. The template is not cached: it is deterministic and cheap. A failed
LLM translation (template fallback) is not cached either, so the next call tries the LLM again.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Literal

from pydantic import Field

from tapas_mcp.agents.translator import (
    ActionSignatures,
    Instruction,
    action_signatures,
    parse_pddl_signatures,
    render_markdown,
    template_instructions,
    translate_steps,
)
from tapas_mcp.errors import Conflict, InvalidInput, NotFound, TapasError
from tapas_mcp.llm import MeteredBackend, UsageMeter, UsageSnapshot
from tapas_mcp.ops.agent_state import load_memory
from tapas_mcp.ops.models import _Out
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.ops.state import TRANSLATIONS_KEY, StoredState, TranslationEntry, read_state, update_state
from tapas_mcp.results import PlanStep
from tapas_mcp.workspaces.models import PlanRecord

__all__ = [
    "MAX_CACHED",
    "STATE_KEY",
    "TranslatePlanResult",
    "cached_translation",
    "find_plan",
    "plan_signatures",
    "translate_plan",
]

STATE_KEY = TRANSLATIONS_KEY
MAX_CACHED = 5
CACHE_BUDGET_BYTES = 24_000
#: plans longer than this are translated by the template only (one LLM reply must hold them all)
MAX_LLM_STEPS = 300


class TranslatePlanResult(_Out):
    """translate_plan: one instruction per plan step, and who wrote them."""

    workspace: str
    plan_id: int = Field(description="the recorded plan that was translated")
    source: Literal["llm", "template"] = Field(description="llm: the translator agent wrote the texts; "
                                                           "template: the deterministic template did")
    instructions: list[Instruction] = Field(default_factory=list, description="one per plan step, in order")
    warnings: list[str] = Field(default_factory=list, description="e.g. why the LLM's texts were not used")
    cached: bool = Field(default=False, description="true: reused from an earlier call for the same plan")
    markdown: str = Field(default="", description="the instructions as a numbered Markdown list")
    usage: UsageSnapshot = Field(default_factory=UsageSnapshot, description="LLM calls and tokens of this call")
    resources: list[str] = Field(default_factory=list)


# ------------------------------------------------------------------------------- inputs


def find_plan(rt: Runtime, workspace: str, plan_id: int | None = None) -> PlanRecord:
    """The workspace's latest plan, or the one with ``plan_id`` (NotFound when there is none)."""
    rt.store.get(workspace)  # not_found for an unknown workspace
    if plan_id is None:
        plan = rt.store.latest_plan(workspace)
        if plan is None:
            raise InvalidInput(f"workspace {workspace} has no plan yet", hint="call solve with the workspace first",
                               details={"workspace": workspace})
        return plan
    if isinstance(plan_id, bool) or not isinstance(plan_id, int) or plan_id < 1:
        raise InvalidInput(f"plan_id must be a positive integer, got {plan_id!r}")
    for plan in rt.store.plans(workspace, limit=1000):
        if plan.id == plan_id:
            return plan
    raise NotFound(f"workspace {workspace} has no plan {plan_id}",
                   hint="omit plan_id for the latest plan; plan ids come from solve results",
                   details={"workspace": workspace, "plan_id": plan_id})


def solved_steps(plan: PlanRecord, workspace: str) -> list[PlanStep]:
    res = plan.result
    status = res.status
    if status != "solved":
        raise InvalidInput(
            f"plan {plan.id} of workspace {workspace} is not a solution (status {status!r})",
            hint="fix the model and call solve again; only a solved plan can be translated",
            details={"workspace": workspace, "plan_id": plan.id, "status": status})
    steps = list(res.plan)
    if not steps:
        raise InvalidInput(
            f"plan {plan.id} of workspace {workspace} has no steps (the goal already holds in the initial state)",
            hint="nothing to execute; change the goal or the initial state and call solve again",
            details={"workspace": workspace, "plan_id": plan.id, "status": status})
    return steps


def plan_signatures(rt: Runtime, workspace: str, plan: PlanRecord) -> ActionSignatures:
    """Signatures of the model ``plan`` was computed from (best effort; ``{}`` when unknown).

    PDDL plans: the domain PDDL text of the version the plan used (its original names, as in the
    plan). UP-code plans: the summary of the build from the plan's source versions, else of the
    latest good build. Either falls back to the other source.
    """

    def from_pddl() -> ActionSignatures:
        version = plan.sources.get("domain_pddl")
        art = rt.store.artifact(workspace, "domain_pddl", version) if version else None
        art = art or rt.store.artifact(workspace, "domain_pddl")
        return parse_pddl_signatures(art.text) if art is not None and art.text else {}

    def from_builds() -> ActionSignatures:
        builds = [b for b in rt.store.builds(workspace, limit=20) if b.ok]
        for b in [b for b in builds if b.sources == plan.sources] + builds:
            sig = action_signatures(b.build.get("summary"))
            if not sig and b.build.get("domain_pddl"):
                sig = parse_pddl_signatures(b.build["domain_pddl"])
            if sig:
                return sig
        return {}

    order = (from_pddl, from_builds) if plan.origin == "pddl" else (from_builds, from_pddl)
    for source in order:
        sig = source()
        if sig:
            return sig
    return {}


def _stale(rt: Runtime, workspace: str, plan: PlanRecord) -> list[str]:
    """A warning when the model changed after ``plan`` was computed (the plan may no longer fit)."""
    now = rt.store.current_versions(workspace)
    changed = [f"{k} v{v} -> v{now[k]}" for k, v in sorted(plan.sources.items()) if k in now and now[k] != v]
    if not changed:
        return []
    return [(f"plan {plan.id} was computed from an older model ({', '.join(changed)}): "
            "call solve for a plan of the current model")]


def _goal_text(rt: Runtime, workspace: str, plan: PlanRecord) -> str | None:
    """The model's goal as text for the translator (when no natural-language goal is known)."""
    if plan.origin == "code":
        for b in rt.store.builds(workspace, limit=5):
            goals = ((b.build.get("summary") or {}) if b.ok else {}).get("goals")
            if goals:
                return "Goal conditions: " + "; ".join(map(str, goals))[:2000]
        return None
    version = plan.sources.get("problem_pddl")
    art = rt.store.artifact(workspace, "problem_pddl", version) if version else None
    text = art.text if art is not None and art.text else ""
    i = text.lower().find("(:goal")
    return ("Goal (PDDL): " + " ".join(text[i:i + 2000].split())) if i >= 0 else None


def plan_digest(steps: list[PlanStep]) -> str:
    text = json.dumps([[s.action, *s.args] for s in steps], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------- cache


def cached_translation(rt: Runtime, workspace: str, plan_id: int) -> TranslationEntry | None:
    """The cache entry of ``plan_id`` (source, digest, warnings, texts). Only LLM translations are
    cached: the template is deterministic and cheap to recompute."""
    return read_state(rt.store, workspace).translations.get(plan_id)


def cached_instructions(rt: Runtime, workspace: str, plan: PlanRecord, steps: list[PlanStep]
                        ) -> tuple[str, list[Instruction], list[str]] | None:
    """(source, instructions, warnings) cached for ``plan`` when the entry still matches ``steps``."""
    entry = cached_translation(rt, workspace, plan.id)
    if entry is None or entry.digest != plan_digest(steps):
        return None
    drafts = template_instructions(steps, plan_signatures(rt, workspace, plan))
    if entry.source == "llm":
        texts = entry.texts
        if texts is None or len(texts) != len(steps) or not all(texts):
            return None
        drafts = [d.model_copy(update={"text": t}) for d, t in zip(drafts, texts)]
    return entry.source, drafts, list(entry.warnings)


def _size(entry: TranslationEntry) -> int:
    return len(entry.model_dump_json(exclude_none=True))


def _store(rt: Runtime, workspace: str, plan_id: int, entry: TranslationEntry) -> bool:
    """Write the cache entry (through :func:`~tapas_mcp.ops.state.update_state`, which retries on a
    concurrent writer); False when it was not written: too large, or the race kept being lost (the
    cache is an optimisation, neither is an error). The newest :data:`MAX_CACHED` entries are kept
    within :data:`CACHE_BUDGET_BYTES` (the workspace state is small and shared with the agents' memory).
    """
    size = _size(entry)
    if size > CACHE_BUDGET_BYTES:
        return False

    def change(state: StoredState) -> None:
        kept, total = {plan_id: entry}, size
        for k in sorted((k for k in state.translations if k != plan_id), reverse=True)[:MAX_CACHED - 1]:
            total += _size(state.translations[k])
            if total > CACHE_BUDGET_BYTES:
                break
            kept[k] = state.translations[k]
        state.set_translations(kept)

    try:
        update_state(rt.store, workspace, change)
        return True
    except (Conflict, InvalidInput):  # InvalidInput: the state as a whole would be too large
        return False


# ------------------------------------------------------------------------------- the operation


async def translate_plan(rt: Runtime, workspace: str, *, plan_id: int | None = None, use_llm: bool | None = None,
                         progress=None, services=None, task: str | None = None,
                         sampling_bridge: Any = None) -> TranslatePlanResult:
    """Translate the workspace's latest plan (or ``plan_id``) into numbered instructions.

    ``use_llm``: None -> the translator LLM when one is configured, else the template; True -> the
    LLM (the template with a warning when none is configured or it fails); False -> the template.
    A cached LLM translation of the same plan is reused whenever the LLM is wanted.
    Errors: unknown workspace or plan id (``not_found``); no plan, or a plan that is not solved or
    has no steps (``invalid_input`` with a hint to call solve).
    """
    if use_llm is not None and not isinstance(use_llm, bool):
        raise InvalidInput(f"use_llm must be true, false or null, got {use_llm!r}")
    plan = find_plan(rt, workspace, plan_id)
    steps = solved_steps(plan, workspace)
    digest = plan_digest(steps)
    services = services or rt.llm
    want_llm = services.configured if use_llm is None else use_llm
    resources = [f"tapas://workspaces/{workspace}/plan", f"tapas://workspaces/{workspace}/instructions"]

    if want_llm:
        cached = cached_instructions(rt, workspace, plan, steps)
        if cached is not None:
            source, instructions, old_warnings = cached
            return TranslatePlanResult(
                workspace=workspace, plan_id=plan.id, source=source, instructions=instructions,
                warnings=_stale(rt, workspace, plan) + [w for w in old_warnings if not w.startswith("plan ")],
                cached=True, markdown=render_markdown(instructions), resources=resources)

    signatures = plan_signatures(rt, workspace, plan)
    warnings: list[str] = _stale(rt, workspace, plan)
    if not signatures:
        warnings.append("no action signatures found for the plan's model: the template uses the plain "
                        "'Action a, b' form")
    meter = UsageMeter()
    backend = None
    if want_llm:
        if not services.configured:
            warnings.append("no LLM is configured (TAPAS_LLM_*): the instructions come from the deterministic template")
        elif len(steps) > MAX_LLM_STEPS:
            warnings.append(f"the plan has {len(steps)} steps (more than {MAX_LLM_STEPS}): "
                            "the instructions come from the deterministic template")
        else:
            try:
                backend = MeteredBackend(services.backend("translator", sampling_bridge=sampling_bridge), meter,
                                         agent="translator")
            except TapasError as exc:  # a misconfigured backend: say so, translate anyway
                warnings.append(f"the translator LLM could not be set up ({exc.code}: {exc.message}); "
                                "the instructions come from the deterministic template")
    if backend is not None:
        if task is None:
            task = load_memory(rt, workspace).descriptions.get("goal") or _goal_text(rt, workspace, plan)
        if progress is not None:
            await progress(f"translator: {len(steps)} plan steps -> instructions")
    outcome = await translate_steps(steps, actions=signatures, backend=backend, task=task, workspace=workspace,
                                    max_tokens=getattr(services.options, "max_tokens", None))
    warnings += outcome.warnings
    if outcome.source == "llm":
        entry = TranslationEntry(source="llm", digest=digest, warnings=list(warnings),
                                 texts=[i.text for i in outcome.instructions])
        if not _store(rt, workspace, plan.id, entry):
            warnings.append("the translation was not cached (too large for the workspace state): "
                            "a repeated call translates again")
    return TranslatePlanResult(
        workspace=workspace, plan_id=plan.id, source=outcome.source, instructions=outcome.instructions,
        warnings=warnings, markdown=render_markdown(outcome.instructions), usage=meter.snapshot(),
        resources=resources)


def instructions_markdown(rt: Runtime, workspace: str) -> str:
    """The latest plan's instructions as a numbered Markdown list: the cached translation when
    there is one, else the template (reading never calls an LLM)."""
    plan = find_plan(rt, workspace)
    steps = solved_steps(plan, workspace)
    header = f"# Instructions for plan {plan.id} of {workspace}\n\n"
    cached = cached_instructions(rt, workspace, plan, steps)
    if cached is not None:
        return header + render_markdown(cached[1]) + f"\n_source: {cached[0]}_\n"
    instructions = template_instructions(steps, plan_signatures(rt, workspace, plan))
    return header + render_markdown(instructions) + "\n_source: template (call translate_plan for the LLM's texts)_\n"
