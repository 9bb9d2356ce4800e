"""Run a planner on a UP problem and report a :class:`tapas_mcp.results.SolveResult`.

Planner choice (``planner="auto"``) follows ``problem.kind``:

* classical (no numeric fluents, no time) -> ``fast-downward`` (Fast Downward, ``lama-first``,
  satisficing); ask for ``fast-downward-opt`` (A* + LM-cut) for optimal plans;
* numeric fluents, all of them bounded integers -> the problem is compiled to a classical one
  (:mod:`tapas_mcp.planning.compile_ints`: one level object per value) and ``fast-downward`` runs on
  it; its plan is mapped back to the original actions and validated against the original numeric
  problem (``compiled: "bounded-integers"``, the ranges in ``message``). ENHSP, then Tamer, are the
  fallbacks. An explicitly named Fast Downward planner uses the compilation too;
* other numeric problems -> ``enhsp`` (honours the timeout; Fast Downward fails on numeric problems
  with INTERNAL_ERROR), falling back to ``tamer`` automatically if ENHSP errors (said in
  ``planner_reason``), which also says why the compilation did not apply;
* temporal -> ``tamer``.

The chosen engine must support ``problem.kind``; otherwise the next candidate is tried, and if none
fits the result is ``unsupported`` with the features that no engine handles. Explicit names are
checked against the planner table (:data:`tapas_mcp.planning.planners.PLANNERS`).

Statuses (as up-fast-downward maps its exit codes): SOLVED_SATISFICING/SOLVED_OPTIMALLY -> solved,
UNSOLVABLE_PROVEN -> unsolvable with ``proven`` true, UNSOLVABLE_INCOMPLETELY (the planner gave up: its
search is incomplete, e.g. Tamer's) -> unsolvable with ``proven`` false, and with ``planner="auto"`` the
next candidate runs (another planner may still find a plan); TIMEOUT -> timeout, UNSUPPORTED_PROBLEM ->
unsupported, MEMOUT/INTERNAL_ERROR/anything else -> error with the planner log tail. Every plan is
checked with UP's PlanValidator (``validation``) and reported in the original PDDL names.

Runs in-process (in the planner worker). Planner output goes to the ``tapas_mcp.planning`` logger
(stderr), never to stdout: UP captures the subprocess output of Fast Downward and ENHSP, and the
credits banner is disabled.
"""

from __future__ import annotations

import logging
import time
import warnings
from typing import Any

from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.planning import planners
from tapas_mcp.planning._up import make_engine, silence
from tapas_mcp.planning.analysis import relaxed_unreachable_goals, unsolvable_hint
from tapas_mcp.planning.compile_ints import COMPILATION, compile_bounded_ints
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.portfolio import slot_for
from tapas_mcp.planning.validate import check_up_plan, from_up_plan
from tapas_mcp.results import ErrorInfo, SolveAttempt, SolveResult, ValidationResult

__all__ = ["MAX_GROUND_ACTIONS", "choose_planner", "grounding_estimate", "solve_problem", "job_solve",
           "compilation_for", "schedule_kind", "second_choice", "LOG_TAIL_CHARS", "warm_up", "explain_result",
           "no_plan_facts"]

log = logging.getLogger("tapas_mcp.planning.solver")

LOG_TAIL_CHARS = 1500
#: refuse to hand a problem to a planner when its actions have more ground instances than this
MAX_GROUND_ACTIONS = 20_000_000

_NUMERIC = {"INT_FLUENTS", "REAL_FLUENTS", "NUMERIC_FLUENTS", "BOUNDED_TYPES"}
_TEMPORAL = {"CONTINUOUS_TIME", "DISCRETE_TIME", "INTERMEDIATE_CONDITIONS_AND_EFFECTS", "TIMED_EFFECTS",
             "TIMED_GOALS", "DURATION_INEQUALITIES"}


def _features(problem: Any, kind: Any = None) -> list[str]:
    return sorted((problem.kind if kind is None else kind).features)


def _supports(problem: Any, name: str, kind: Any = None) -> tuple[bool, list[str]]:
    """Does engine ``name`` support the problem's kind (``kind``: ``problem.kind``, if known)? (yes/no,
    unsupported features)."""
    env = silence(problem.environment)
    try:
        cls = env.factory.engine(planners.get(name).engine)
    except Exception as exc:  # engine not installed
        return False, [f"engine not available: {exc}"]
    kind = problem.kind if kind is None else kind
    if cls.supports(kind):
        return True, []
    missing = sorted(set(kind.features) - set(cls.supported_kind().features))
    return False, missing or ["(combination of features)"]


def choose_planner(problem: Any, planner: str = "auto", compilation: Any = None, *,
                   kind: Any = None) -> tuple[list[str], str]:
    """Candidate planners in order and the reason for the first; raises InvalidInput on a bad name.

    ``compilation`` (an :class:`~tapas_mcp.planning.compile_ints.IntCompilation` of a numeric
    problem) puts Fast Downward first when the problem compiled."""
    name = (planner or "auto").strip().lower()
    if name != "auto" and not planners.known(name):
        raise InvalidInput(f"unknown planner {planner!r}", hint="valid planners: auto, " + ", ".join(planners.NAMES),
                           details={"valid": ["auto", *planners.NAMES]})
    feats = set(_features(problem, kind))
    if name != "auto":
        if planners.on_compilation(name) and compilation is not None and compilation.compiled:
            return [name], f"{name} was requested; it runs on the bounded-integer compilation of the numeric problem"
        return [name], f"{name} was requested"
    if feats & _TEMPORAL:
        return ["tamer"], "temporal problem (" + ", ".join(sorted(feats & _TEMPORAL)) + "): Tamer handles time"
    if feats & _NUMERIC:
        numeric = "numeric fluents (" + ", ".join(sorted(feats & _NUMERIC)) + ")"
        if compilation is not None and compilation.compiled:
            return (["fast-downward", "enhsp", "tamer"],
                    f"{numeric}, all bounded integers: compiled to a classical problem (bounded-integers: one level "
                    "object per value) for Fast Downward (lama-first); ENHSP, then Tamer, as fallback")
        why = f" (not compiled for Fast Downward: {compilation.reason})" if compilation is not None else ""
        return (["enhsp", "tamer"],
                f"{numeric}: ENHSP (Fast Downward does not support numeric planning{why}); Tamer as fallback")
    return (["fast-downward", "enhsp", "tamer"],
            "classical problem: Fast Downward (lama-first, satisficing)")


def grounding_estimate(problem: Any) -> list[tuple[str, int]]:
    """Upper bound of ground instances per action, largest first. Cheap: no grounding happens.

    Each parameter ranges over the objects of its type that can satisfy the action's static
    preconditions (atoms of fluents no action changes, true in the initial state): in an untyped
    domain ``(airplane ?a)`` limits ``?a`` to the airplanes, as a planner's own reachability-based
    grounding would. The bound is the product of these domain sizes."""
    counts: dict[Any, int] = {}
    static = _static_true_atoms(problem)
    out = []
    for a in problem.actions:
        allowed = _static_parameter_domains(a, static)
        n = 1
        for p in a.parameters:
            t = p.type
            if p.name in allowed:
                n *= len(allowed[p.name])
            elif t.is_user_type():
                if t not in counts:
                    counts[t] = len(list(problem.objects(t)))
                n *= counts[t]
            elif t.is_bool_type():
                n *= 2
            elif t.is_int_type() and t.lower_bound is not None and t.upper_bound is not None:
                n *= t.upper_bound - t.lower_bound + 1
        out.append((a.name, n))
    return sorted(out, key=lambda x: -x[1])


def _static_true_atoms(problem: Any) -> dict[Any, list[tuple]]:
    """Boolean fluents that no effect changes (and that default to false) -> their true atoms'
    arguments in the initial state."""
    changed = set()
    for a in problem.actions:
        for e in getattr(a, "effects", []):
            changed.add(e.fluent.fluent())
    defaults = problem.fluents_defaults
    static = {f: [] for f in problem.fluents
              if f.type.is_bool_type() and f not in changed
              and (defaults.get(f) is None or defaults[f].is_false())}
    for fe, v in problem.explicit_initial_values.items():
        f = fe.fluent()
        if f in static and v.is_true():
            static[f].append(tuple(fe.args))
    return static


def _static_parameter_domains(action: Any, static: dict[Any, list[tuple]]) -> dict[str, set]:
    """Parameter name -> the objects that can satisfy the action's positive static preconditions."""
    allowed: dict[str, set] = {}
    stack = list(getattr(action, "preconditions", []))
    while stack:
        c = stack.pop()
        if c.is_and():
            stack.extend(c.args)
            continue
        if not c.is_fluent_exp() or c.fluent() not in static:
            continue
        tuples = static[c.fluent()]
        consts = [(i, x) for i, x in enumerate(c.args) if not x.is_parameter_exp()]
        if any(not x.is_object_exp() for _, x in consts):
            continue
        rows = [t for t in tuples if all(t[i] == x for i, x in consts)]
        for i, x in enumerate(c.args):
            if x.is_parameter_exp():
                name = x.parameter().name
                vals = {t[i] for t in rows}
                allowed[name] = vals if name not in allowed else allowed[name] & vals
    return allowed


def _log_tail(res: Any) -> str:
    text = "\n".join(m.message for m in (res.log_messages or []) if m.message)
    return text[-LOG_TAIL_CHARS:].strip()


def _status(name: str) -> str:
    if name in ("SOLVED_SATISFICING", "SOLVED_OPTIMALLY"):
        return "solved"
    if name in ("UNSOLVABLE_PROVEN", "UNSOLVABLE_INCOMPLETELY"):
        return "unsolvable"
    if name == "TIMEOUT":
        return "timeout"
    if name == "UNSUPPORTED_PROBLEM":
        return "unsupported"
    return "error"


def _run(problem: Any, name: str, timeout_s: float, params: dict | None = None) -> tuple[Any | None, float, str | None]:
    """Run one engine; (UP result or None, seconds, exception text)."""
    t0 = time.monotonic()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with make_engine(problem, name, **(params or {})) as engine:
                if not planners.get(name).honours_timeout:  # Tamer: in-process C++ (the worker's wall clock kills it)
                    res = engine.solve(problem)
                else:
                    res = engine.solve(problem, timeout=timeout_s)
    except Exception as exc:
        log.warning("planner %s raised %s: %s", name, type(exc).__name__, exc)
        return None, time.monotonic() - t0, f"{type(exc).__name__}: {exc}"
    elapsed = time.monotonic() - t0
    tail = _log_tail(res)
    if tail:
        log.debug("planner %s output (tail):\n%s", name, tail)
    return res, elapsed, None


def _cost(problem: Any, metrics: dict, length: int) -> float | None:
    for key in ("MinimizeActionCosts", "MinimizeSequentialPlanLength", "MinimizeMakespan",
                "MinimizeExpressionOnFinalState", "MaximizeExpressionOnFinalState"):
        if key in metrics and metrics[key] is not None:
            try:
                return float(metrics[key])
            except (TypeError, ValueError):
                pass
    return float(length)


def solve_problem(problem: Any, planner: str = "auto", timeout_s: float = 60.0, *,
                  engine_params: dict | None = None, names: NameMap = NO_NAMES) -> SolveResult:
    """Solve a UP problem (see the module docstring). Errors become data in the result.

    ``names``: the map back of the PDDL reader's renames (``load_pddl(...).names``): the plan and the
    messages are reported in the user's names. Two rewrites are undone on the way out, each by its own
    result: the bounded-integer compilation's (:meth:`~tapas_mcp.planning.compile_ints.IntCompilation.map_back_plan`),
    then the reader's (``names``).

    ``engine_params`` (programmatic use only, e.g. benchmarks) are passed to the UP engine of an
    explicitly named planner, e.g. ``{"fast_downward_search_config": "eager(single(hmax()))"}``.
    ``InvalidInput`` is raised only for an unknown planner name or a non-positive timeout.
    """
    if not timeout_s or timeout_s <= 0:
        raise InvalidInput(f"timeout_s must be positive, got {timeout_s!r}")
    t_start = time.monotonic()
    # UP computes problem.kind afresh on every access (3-9 ms on the LLM+P problems): once here
    kind = problem.kind
    feats = _features(problem, kind)
    comp = compilation_for(problem, planner, kind=kind, names=names)
    candidates, reason = choose_planner(problem, planner, comp, kind=kind)

    def target(name: str) -> Any:  # Fast Downward runs on the compiled problem, the others on the original
        return comp.problem if comp is not None and comp.compiled and planners.on_compilation(name) else problem
    est = grounding_estimate(problem)
    total = sum(n for _, n in est)
    if total > MAX_GROUND_ACTIONS:
        worst = ", ".join(f"{names.action(a)}: {n:.2g}" for a, n in est[:3])
        msg = (f"the problem is too large to ground: about {total:.2g} ground actions (limit {MAX_GROUND_ACTIONS:.0g}; "
               f"largest: {worst})")
        return SolveResult(status="error", planner=candidates[0], planner_reason=reason, features=feats, message=msg,
                           error=ErrorInfo(code="too_large", message=msg,
                                           hint="use fewer action parameters or fewer objects per type (more specific "
                                                "types)", details={"ground_actions": total}),
                           total_time_s=round(time.monotonic() - t_start, 4))
    explicit = len(candidates) == 1 and planner not in ("auto", None, "")

    skipped: list[str] = []
    runnable: list[str] = []
    for c in candidates:
        ok, missing = _supports(target(c), c, kind if target(c) is problem else None)
        if ok:
            runnable.append(c)
        else:
            skipped.append(f"{c} does not support: {', '.join(missing)}")
    if not runnable:
        msg = "; ".join(skipped)
        if comp is not None and not comp.compiled:
            msg += f"; {comp.summary()}"
        return SolveResult(status="unsupported", planner=candidates[0], planner_reason=reason, features=feats,
                           message=f"no planner supports this problem ({msg})",
                           error=ErrorInfo(code="unsupported", message=msg,
                                           hint="valid planners: " + ", ".join(planners.NAMES)),
                           total_time_s=time.monotonic() - t_start)
    if skipped and runnable[0] != candidates[0]:
        reason += f"; {skipped[0]}, so {runnable[0]} runs"

    attempts: list[SolveAttempt] = []
    result: SolveResult | None = None
    gave_up: SolveResult | None = None  # an unsolvable result that is not a proof, while fallbacks run
    for i, name in enumerate(runnable):
        remaining = timeout_s - (time.monotonic() - t_start)
        if i > 0 and remaining <= 0.5:
            break
        res, elapsed, exc_text = _run(target(name), name, max(remaining, 0.1),
                                      engine_params if explicit else None)
        on_compiled = target(name) is not problem
        if res is None:
            status, tail, status_name = "error", exc_text or "", "EXCEPTION"
        else:
            status_name = res.status.name
            status, tail = _status(status_name), _log_tail(res)
        planner_time = elapsed
        if res is not None and res.metrics and "engine_internal_time" in res.metrics:
            try:
                planner_time = float(res.metrics["engine_internal_time"])
            except ValueError:
                pass
        attempts.append(SolveAttempt(planner=name + (" (compiled)" if on_compiled else ""),
                                     time_s=round(elapsed, 2), outcome=status))
        if status == "solved" and res.plan is not None:
            up_plan = comp.map_back_plan(res.plan) if on_compiled else res.plan  # type: ignore[union-attr]
            steps = from_up_plan(problem, up_plan, names)
            try:
                validation, metrics = check_up_plan(problem, up_plan, names)
            except Exception as exc:  # validator cannot handle this kind: report, do not fail
                validation, metrics = ValidationResult(valid=None, reason=f"not validated: {exc}"), {}
            result = SolveResult(status="solved", planner=name, planner_reason=reason, plan=steps, length=len(steps),
                                 cost=_cost(problem, metrics, len(steps)), planner_time_s=round(planner_time, 4),
                                 validation=validation, features=feats,
                                 message=("optimal plan" if status_name == "SOLVED_OPTIMALLY"
                                          or planners.get(name).optimal else "plan found")
                                 + (f" on the compiled problem ({comp.ranges()}), mapped back to the original actions"
                                    if on_compiled else "")
                                 + ("" if validation.valid else f"; but validation failed: {validation.reason}"))
            break
        proven = status == "unsolvable" and status_name == "UNSOLVABLE_PROVEN"
        message = {
            "unsolvable": ("the problem has no plan (proven)" if proven else
                           f"no plan found, not proven unsolvable ({name}'s search gave up; its search is incomplete)")
                          + (" on the compiled problem, which has the same reachable states" if on_compiled else "")
                          + ("; " + "; ".join(comp.impossible_goals) if on_compiled and comp.impossible_goals else ""),
            "timeout": f"no plan within {timeout_s:g} s",
            "unsupported": f"{name} reports the problem as unsupported",
            "error": f"{name} failed ({status_name})",
        }[status]
        err = None
        if status in ("error", "unsupported"):
            err = ErrorInfo(code="planner_error" if status == "error" else "unsupported", message=message,
                            details={"planner_status": status_name, "log_tail": tail})
        result = SolveResult(status=status, proven=proven, planner=name, planner_reason=reason, features=feats,
                             planner_time_s=round(planner_time, 4), message=message, error=err)
        incomplete = status == "unsolvable" and not proven
        if (status == "error" or incomplete) and not explicit and i + 1 < len(runnable):
            what = "gave up without a plan (not a proof)" if incomplete else f"failed ({status_name})"
            reason += f"; {name} {what}, falling back to {runnable[i + 1]}"
            if not planners.get(runnable[i + 1]).honours_timeout:
                reason += f" ({runnable[i + 1]} ignores the timeout)"
            gave_up = result if incomplete else gave_up
            continue
        break
    assert result is not None
    if gave_up is not None and result.status != "solved" and not result.proven:
        result = gave_up  # the fallbacks neither found a plan nor proved there is none: the first "no plan" stands
    result.planner_reason = reason
    result.attempts = attempts
    if planners.on_compilation(result.planner) and target(result.planner) is not problem:
        result.compiled = COMPILATION
    result.total_time_s = round(time.monotonic() - t_start, 4)
    return result


def compilation_for(problem: Any, planner: str = "auto", *, kind: Any = None, names: NameMap = NO_NAMES) -> Any:
    """The bounded-integer compilation of a numeric, non-temporal problem that Fast Downward may run
    on (an :class:`~tapas_mcp.planning.compile_ints.IntCompilation`, compiled or with the reason it
    is not), or None: the problem is not numeric, is temporal, or ``planner`` is not Fast Downward."""
    feats = set(_features(problem, kind))
    name = (planner or "auto").strip().lower()
    if not feats & _NUMERIC or feats & _TEMPORAL or (name != "auto" and not planners.on_compilation(name)):
        return None
    t0 = time.monotonic()
    comp = compile_bounded_ints(problem, names)
    log.info("%s (%.3f s)", comp.summary(), time.monotonic() - t0)
    return comp


def schedule_kind(problem: Any) -> str:
    """The portfolio schedule's kind of a UP problem (:data:`tapas_mcp.planning.portfolio.KINDS`; the
    compilation is tried only for numeric problems)."""
    feats = set(_features(problem))
    if feats & _TEMPORAL:
        return "temporal"
    if not feats & _NUMERIC:
        return "classical"
    comp = compilation_for(problem)
    return "numeric-compiled" if comp is not None and comp.compiled else "numeric"


def second_choice(problem: Any, default: str) -> tuple[str | None, str | None, float]:
    """The planner of the portfolio's second (staggered) job, from the schedule
    (:data:`tapas_mcp.planning.portfolio.SCHEDULE`) by the problem's kind: Fast Downward's h^max
    configuration for a classical problem, ENHSP on the original problem when the first job runs Fast
    Downward on a bounded-integer compilation: (planner, why or None, share of the budget left);
    (None, why, 0) when the kind has no second slot. ``default`` is the planner the parent named
    (the classical second slot's), said in ``why`` only when the kind picks another."""
    kind = schedule_kind(problem)
    slot = slot_for(kind, 1)
    if slot is None:
        return None, f"the portfolio schedule has no second configuration for a {kind} problem", 0.0
    return slot.planner, (slot.why if slot.planner != default else None), slot.share


def job_solve(payload: dict) -> dict:
    """Sandbox job ``solve``: ``{"domain", "problem", "planner"?, "timeout_s"?, "slot"?}`` -> ``SolveResult`` json
    (``slot: "second"``: the portfolio's second job, whose planner :func:`second_choice` picks),
    or ``{"error": ErrorInfo json}`` for bad PDDL (code ``pddl_error``) or a bad planner name / timeout."""
    try:
        parsed = load_pddl(payload["domain"], payload["problem"],
                           max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
        planner, why = payload.get("planner") or "auto", None
        timeout = float(payload.get("timeout_s") or 60.0)
        if payload.get("slot") == "second":
            planner, why, share = second_choice(parsed.problem, planner)
            if planner is None:  # non-decisive: the first job's answer stands
                return SolveResult(status="unsupported", planner=payload.get("planner"), message=why).model_dump(
                    mode="json")
            timeout *= share
        res = solve_problem(parsed.problem, planner, timeout, names=parsed.names)
        if why:
            res.planner_reason = f"{why}; {res.planner_reason}"
    except TapasError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    explain_result(res, parsed.problem, parsed.names)
    if parsed.notes:
        res.message = (res.message or "") + " (PDDL notes: " + "; ".join(parsed.notes) + ")"
    return res.model_dump(mode="json")


def explain_result(res: SolveResult, problem: Any, names: NameMap = NO_NAMES) -> SolveResult:
    """Say why: an unsolvable result gets the goal atoms that are unreachable even ignoring delete
    effects (message, ``error.hint``, ``error.details.unreachable_goals``) and whether it is a proof
    (``error.details.proven``; the hint says to try another planner when it is not); an empty plan says that
    the goal already holds initially."""
    if res.status == "unsolvable":
        unreachable = relaxed_unreachable_goals(problem)
        if unreachable:
            unreachable = [names.display(a) for a in unreachable]
        if unreachable:
            res.message = (res.message or "no plan") + "; unreachable goal atom(s): " + ", ".join(unreachable[:20])
        hint = unsolvable_hint(unreachable)
        if not res.proven and not unreachable:  # no proof, and the relaxation does not show one either
            hint = ("not proven: the planner's search gave up without a plan, so a plan may still exist; try "
                    "another planner (planner=enhsp or fast-downward) before changing the model. " + hint)
        details: dict = {"unreachable_goals": unreachable} if unreachable is not None else {}
        res.error = ErrorInfo(code="unsolvable", message=res.message or "the problem has no plan", hint=hint,
                              details={**details, "proven": res.proven})
    elif res.status == "solved" and not res.plan:
        res.message = ((res.message or "plan found") + "; the goal already holds in the initial state, so the empty "
                       "plan solves it (check that the goal describes the desired final state, not the current one)")
    return res


def no_plan_facts(problem: Any, names: NameMap = NO_NAMES) -> dict:
    """Facts for a problem without a plan: ``{"unreachable": goal atoms unreachable ignoring deletes
    (None: not analysed), "ground_actions": estimate, "analysed": "original" | "bounded-integer
    compilation" | None}``. A numeric problem is analysed on its bounded-integer compilation (same
    reachable states) when there is one; goal atoms are reported in the original PDDL names."""
    out: dict = {"unreachable": None, "ground_actions": None, "analysed": None}
    try:
        out["ground_actions"] = int(sum(n for _, n in grounding_estimate(problem)))
    except Exception as exc:  # noqa: BLE001 - best effort
        log.debug("grounding estimate unavailable: %r", exc)
    target, label = problem, "original"
    try:
        comp = compilation_for(problem, names=names)  # None: not numeric (or temporal), analysed as it is
    except Exception as exc:  # noqa: BLE001
        log.debug("compilation for the analysis failed: %r", exc)
        target = None
    else:
        if comp is not None:
            target, label = (comp.problem, "bounded-integer compilation") if comp.compiled else (None, None)
    if target is not None:
        found = relaxed_unreachable_goals(target)
        if found is not None:
            out["unreachable"] = [names.display(a) for a in found]
            out["analysed"] = label
    return out


_WARM_DOMAIN = """(define (domain warm) (:requirements :strips :typing) (:types thing)
  (:predicates (held ?t - thing) (free))
  (:action grab :parameters (?t - thing) :precondition (free) :effect (and (held ?t) (not (free)))))"""
_WARM_PROBLEM = "(define (problem warm1) (:domain warm) (:objects a - thing) (:init (free)) (:goal (held a)))"


def warm_up() -> None:
    """Run the solve path once on a one-action problem, without starting a planner: the zygote calls
    this before forking, so each job's child starts with the caches a long-running process has
    (regular expressions, UP's lazily built tables, pydantic's validators, the plan reader:
    ``_up.plan_reader``) instead of filling them itself on every job."""
    from unified_planning.io import PDDLWriter  # heavy (UP): the zygote's warm-up only



    problem = load_pddl(_WARM_DOMAIN, _WARM_PROBLEM).problem
    comp = compilation_for(problem)
    choose_planner(problem, "auto", comp)
    grounding_estimate(problem)
    for name in planners.NAMES:
        _supports(problem, name)
    writer = PDDLWriter(problem)
    writer.get_domain(), writer.get_problem()
    plan = make_engine(problem, "fast-downward")._plan_from_str(problem, "(grab a)", writer.get_item_named)
    steps = from_up_plan(problem, plan)
    validation, _ = check_up_plan(problem, plan)
    SolveResult(status="solved", planner="fast-downward", plan=steps, length=len(steps), validation=validation,
                attempts=[SolveAttempt(planner="fast-downward", time_s=0.0, outcome="solved")]).model_dump(mode="json")
