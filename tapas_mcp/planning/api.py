"""Facade over the sandbox pool: every UP-heavy job runs in a limited child process.

* ``build_model``: hostile UP code -> gate in this process (fast, LLM-readable feedback), then the
  sandboxed run (profile ``code``: full OS lockdown) -> :class:`ModelBuild`.
* ``parse_pddl``: untrusted PDDL -> parsed and summarised in a locked-down child.
* ``solve_pddl`` / ``validate_pddl``: planners run in a child (profile ``planner``) with a wall-clock
  kill, so a hung planner never hangs the server.

All functions are ``async``; cancelling the awaiting task kills the job's process.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from tapas_mcp.config import Settings
from tapas_mcp.errors import InvalidInput, JobFailed, JobTimeout, PDDLError
from tapas_mcp.planning import portfolio
from tapas_mcp.planning.analysis import timeout_hint
from tapas_mcp.planning.sandbox import check_code
from tapas_mcp.results import (
    CodeIssue,
    CodePart,
    ErrorInfo,
    ModelBuild,
    ModelSummary,
    PlanStep,
    SolveAttempt,
    STAGES,
    SolveResult,
    Stage,
    ValidationResult,
)

__all__ = ["build_model", "parse_pddl", "solve_pddl", "validate_pddl", "unreachable_goals", "simulate_plan",
           "ParsedPDDL"]


class ParsedPDDL(dict):
    """``{"summary": ModelSummary, "domain": str, "problem": str|None, "notes": [str]}``."""


def _check_size(text: str | None, limit: int, what: str) -> None:
    if text is None:
        return
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > limit:
        raise InvalidInput(f"{what} is {size} bytes; the limit is {limit}", hint=f"send at most {limit} bytes")


async def build_model(pool, settings: Settings, parts: list[CodePart], stage: Stage) -> ModelBuild:
    """Gate every part, then run them (domain -> ... -> ``stage``) in the sandbox."""
    started = time.perf_counter()
    wanted = [p for p in parts if STAGES.index(p.stage) <= STAGES.index(stage)]
    issues: list[CodeIssue] = []
    for part in wanted:
        _check_size(part.code, settings.max_code_bytes, f"the {part.stage} code")
        issues.extend(check_code(part.code, part.stage, max_bytes=settings.max_code_bytes))
    if issues:
        return ModelBuild(ok=False, stage=stage, issues=issues, elapsed_s=time.perf_counter() - started)
    payload = {"parts": [p.model_dump(mode="json") for p in wanted], "stage": stage}
    try:
        raw = await pool.run_async(
            "build_model", payload, profile="code", timeout_s=settings.sandbox_wall_s, cpu_s=settings.sandbox_cpu_s,
            memory_mb=settings.sandbox_memory_mb,
        )
    except (JobTimeout, JobFailed) as exc:
        issue = CodeIssue(
            part="combined",
            kind="limit",
            message=exc.message,
            hint="make the code finish quickly: no loops over huge ranges, no sleeping, no large data",
        )
        return ModelBuild(ok=False, stage=stage, issues=[issue], elapsed_s=time.perf_counter() - started)
    build = ModelBuild.model_validate(raw)
    build.sandbox = pool.report()
    build.elapsed_s = time.perf_counter() - started
    return build


def _pddl_error(exc: JobFailed) -> PDDLError:
    d = exc.details or {}
    if d.get("exception_type") == "PDDLError" or d.get("code") == "pddl_error":
        return PDDLError(d.get("message") or exc.message, hint=d.get("hint"))
    return PDDLError(exc.message)


async def parse_pddl(pool, settings: Settings, domain: str, problem: str | None) -> ParsedPDDL:
    _check_size(domain, settings.max_pddl_bytes, "the domain PDDL")
    _check_size(problem, settings.max_pddl_bytes, "the problem PDDL")
    try:
        raw = await pool.run_async(
            "parse_pddl", {"domain": domain, "problem": problem}, profile="code",
            timeout_s=settings.sandbox_wall_s, cpu_s=settings.sandbox_cpu_s, memory_mb=settings.sandbox_memory_mb,
        )
    except JobTimeout:
        raise PDDLError(
            f"parsing the PDDL took longer than {settings.sandbox_wall_s:g} s", hint="send a smaller problem"
        ) from None
    except JobFailed as exc:
        raise _pddl_error(exc) from None
    _raise_job_error(raw)
    out = ParsedPDDL(raw)
    out["summary"] = ModelSummary.model_validate(raw["summary"])
    return out


def _raise_job_error(raw: dict[str, Any]) -> None:
    err = raw.get("error") if isinstance(raw, dict) else None
    if err and not raw.get("status"):
        info = ErrorInfo.model_validate(err)
        cls = {"pddl_error": PDDLError, "invalid_input": InvalidInput}.get(info.code, JobFailed)
        raise cls(info.message, code=info.code, hint=info.hint, details=info.details)


#: ``planner="auto"`` runs the portfolio schedule (:data:`tapas_mcp.planning.portfolio.SCHEDULE`):
#: when the first choice has not finished after the second slot's start, a second configuration
#: races it on the other core, within the same budget (the job picks it by the problem's kind:
#: ``solver.second_choice``). The first valid plan wins and the loser's process is killed. These
#: names are the schedule's values, for callers and tests.
PORTFOLIO_STAGGER_S = portfolio.stagger_s()
PORTFOLIO_SECOND = portfolio.second_planner()


async def _solve_job(pool, settings: Settings, domain: str, problem: str, planner: str, timeout: float,
                     slot: str | None = None) -> SolveResult:
    started = time.perf_counter()
    payload = {"domain": domain, "problem": problem, "planner": planner, "timeout_s": timeout}
    if slot:
        payload["slot"] = slot
    try:
        raw = await pool.run_async(
            "solve", payload,
            profile="planner", timeout_s=timeout + 15.0, memory_mb=settings.planner_memory_mb,
        )
    except JobTimeout:
        return SolveResult(
            status="timeout", planner=planner, message=f"no plan within {timeout:g} s (planner process killed)",
            total_time_s=time.perf_counter() - started,
            attempts=[SolveAttempt(planner=planner, time_s=round(time.perf_counter() - started, 2),
                                   outcome="timeout")],
        )
    except JobFailed as exc:
        if (exc.details or {}).get("code") == "pddl_error":
            raise _pddl_error(exc) from None
        return SolveResult(status="error", planner=planner, message=exc.message, error=exc.to_info(),
                           total_time_s=time.perf_counter() - started)
    _raise_job_error(raw)
    return SolveResult.model_validate(raw)


async def solve_pddl(
    pool, settings: Settings, domain: str, problem: str, planner: str = "auto", timeout_s: float | None = None,
    *, stagger_s: float | None = None,
) -> SolveResult:
    """Solve in a planner worker. ``planner="auto"`` runs the staggered portfolio schedule
    (``stagger_s``: when the second slot starts; default the schedule's)."""
    _check_size(domain, settings.max_pddl_bytes, "the domain PDDL")
    _check_size(problem, settings.max_pddl_bytes, "the problem PDDL")
    timeout = float(timeout_s or settings.planner_timeout_s)
    stagger_s = portfolio.stagger_s() if stagger_s is None else stagger_s
    started = time.perf_counter()
    if planner != "auto" or timeout <= stagger_s + 1.0:
        result = await _solve_job(pool, settings, domain, problem, planner, timeout)
    else:
        result = await _race(pool, settings, domain, problem, timeout, stagger_s)
    if result.status == "timeout":
        await _explain_timeout(pool, settings, domain, problem, result, timeout)
    result.total_time_s = time.perf_counter() - started
    return result


#: the explanation of a timeout (relaxed reachability, grounding size) gets at most this many seconds
EXPLAIN_WALL_S = 20.0


async def _explain_timeout(pool, settings: Settings, domain: str, problem: str, res: SolveResult,
                           timeout: float) -> None:
    """Make a ``timeout`` say what was tried and what is known: the configurations (``attempts``), the
    relaxed-reachability verdict (``relaxed_reachable``, the unreachable goals), the grounded size
    (``ground_actions``) and a hint, in ``message`` and ``error`` (code ``timeout``)."""
    facts: dict = {}
    try:
        raw = await pool.run_async("explain_no_plan", {"domain": domain, "problem": problem}, profile="code",
                                   timeout_s=min(settings.sandbox_wall_s, EXPLAIN_WALL_S),
                                   cpu_s=settings.sandbox_cpu_s, memory_mb=settings.sandbox_memory_mb)
        facts = raw if isinstance(raw, dict) and not raw.get("error") else {}
    except (JobTimeout, JobFailed) as exc:
        facts = {"failed": exc.message}
    except Exception as exc:  # noqa: BLE001 - the explanation is best effort; the timeout stands
        facts = {"failed": f"{type(exc).__name__}: {exc}"}
    unreachable = facts.get("unreachable")
    unreachable = list(unreachable) if isinstance(unreachable, list) else None
    res.relaxed_reachable = None if unreachable is None else not unreachable
    if isinstance(facts.get("ground_actions"), int):
        res.ground_actions = facts["ground_actions"]
    tried = ", ".join(f"{a.planner} {a.outcome}" + (f" after {a.time_s:g} s" if a.time_s is not None else "")
                      for a in res.attempts) or (res.planner or "the planner")
    if unreachable:
        verdict = ("goal atom(s) unreachable even ignoring delete effects, so the model has no plan: "
                   + ", ".join(unreachable[:10]) + (f" and {len(unreachable) - 10} more" if len(unreachable) > 10
                                                     else ""))
    elif unreachable == []:
        verdict = "every goal atom is reachable ignoring delete effects"
    else:
        verdict = "relaxed reachability not analysed" + (
            f" ({facts['analysed']})" if facts.get("analysed") else " (numeric/temporal, too large, or failed)")
    size = f"about {res.ground_actions:,} ground actions" if res.ground_actions is not None else None
    head = res.message or f"no plan within {timeout:g} s"
    res.message = "; ".join(x for x in (head, f"tried: {tried}", verdict, size) if x)
    details = {"unreachable_goals": unreachable, "analysed": facts.get("analysed")} if unreachable is not None else {}
    res.error = ErrorInfo(code="timeout", message=res.message, hint=timeout_hint(unreachable, timeout),
                          details=details)


def _gave_up(res: SolveResult) -> bool:
    """An ``unsolvable`` that is not a proof (the planner's search gave up): not decisive in the race."""
    return res.status == "unsolvable" and not res.proven


async def _race(pool, settings: Settings, domain: str, problem: str, timeout: float, stagger_s: float) -> SolveResult:
    first = asyncio.ensure_future(_solve_job(pool, settings, domain, problem, "auto", timeout))
    second: asyncio.Future | None = None
    try:
        done, _ = await asyncio.wait({first}, timeout=stagger_s)
        if first in done and not _gave_up(first.result()):  # a "no plan" that is no proof: the second job runs
            return first.result()
        primary_planner = "the first choice"
        second = asyncio.ensure_future(
            _solve_job(pool, settings, domain, problem, PORTFOLIO_SECOND, max(1.0, timeout - stagger_s), "second"))
        pending = {first, second}
        while pending:
            done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                res = task.result()
                decisive = res.status == "solved" or (task is first and res.status == "unsolvable" and res.proven)
                if not decisive:
                    continue
                other = second if task is first else first
                other.cancel()
                res.attempts = [*res.attempts, SolveAttempt(
                    planner="the first choice" if task is second else PORTFOLIO_SECOND + " (second job)",
                    outcome="stopped")]
                if task is second:
                    name = res.planner or PORTFOLIO_SECOND
                    what = (portfolio.SCHEDULE["classical"][1].why if name == PORTFOLIO_SECOND
                            else res.planner_reason or "the portfolio's second configuration")
                    res.planner_reason = (
                        f"{name}: {primary_planner} (auto choice) had no plan after {stagger_s:g} s, so "
                        f"{name} ({what}) raced it and found the plan first"
                    )
                else:
                    res.planner_reason = (res.planner_reason or "") + (
                        f"; won a staggered race against the second configuration (started after {stagger_s:g} s)")
                return res
        res = first.result()
        alt = second.result()
        if _gave_up(res) and alt.status == "unsolvable" and alt.proven:
            res, alt = alt, res  # the second job proved what the first only gave up on
        res.attempts = [*res.attempts, *alt.attempts] or res.attempts
        res.message = (res.message or "") + f" ({alt.planner or PORTFOLIO_SECOND} also ran: {alt.status}" + (
            f", {alt.message}" if alt.message else "") + ")"
        return res
    finally:
        for task in (first, second):
            if task is not None and not task.done():
                task.cancel()


async def validate_pddl(
    pool, settings: Settings, domain: str, problem: str, plan: list[PlanStep] | str
) -> ValidationResult:
    _check_size(domain, settings.max_pddl_bytes, "the domain PDDL")
    _check_size(problem, settings.max_pddl_bytes, "the problem PDDL")
    plan_payload: Any = plan if isinstance(plan, str) else [s.model_dump(mode="json") for s in plan]
    try:
        raw = await pool.run_async(
            "validate", {"domain": domain, "problem": problem, "plan": plan_payload}, profile="code",
            timeout_s=settings.sandbox_wall_s, cpu_s=settings.sandbox_cpu_s, memory_mb=settings.sandbox_memory_mb,
        )
    except JobTimeout:
        raise InvalidInput(f"validation took longer than {settings.sandbox_wall_s:g} s") from None
    except JobFailed as exc:
        raise _pddl_error(exc) from None
    _raise_job_error(raw)
    return ValidationResult.model_validate(raw)


async def unreachable_goals(pool, settings: Settings, domain: str, problem: str) -> list[str] | None:
    """Goal atoms unreachable even ignoring delete effects (None: the analysis does not apply or failed)."""
    try:
        raw = await pool.run_async("unreachable_goals", {"domain": domain, "problem": problem}, profile="code",
                                   timeout_s=settings.sandbox_wall_s, cpu_s=settings.sandbox_cpu_s,
                                   memory_mb=settings.sandbox_memory_mb)
    except (JobTimeout, JobFailed):
        return None
    return raw.get("unreachable") if isinstance(raw, dict) else None


async def simulate_plan(pool, settings: Settings, domain: str, problem: str, plan: list[PlanStep]) -> dict:
    """What ``plan`` does (UP's sequential simulator, in the sandbox): the facts initially and at the end
    and each step's added and deleted facts, see :func:`tapas_mcp.planning.simulate.simulate`."""
    try:
        raw = await pool.run_async("simulate", {"domain": domain, "problem": problem,
                                                "plan": [s.model_dump(mode="json") for s in plan]},
                                   profile="code", timeout_s=settings.sandbox_wall_s, cpu_s=settings.sandbox_cpu_s,
                                   memory_mb=settings.sandbox_memory_mb)
    except JobTimeout:
        raise InvalidInput(f"simulating the plan took longer than {settings.sandbox_wall_s:g} s") from None
    except JobFailed as exc:
        raise _pddl_error(exc) from None
    _raise_job_error(raw)
    return raw
