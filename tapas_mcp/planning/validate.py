"""Plan validation with unified-planning: verdict, first inapplicable step, unsatisfied goals.

Plans are given in the ORIGINAL PDDL names (as printed by :mod:`tapas_mcp.planning.solver`):
:func:`validate_plan` maps them to the internal names of a problem read by
:func:`tapas_mcp.planning.pddl_io.load_pddl` (the ``names=`` its result carries: a ``pddl.names.NameMap``),
builds a UP plan, runs UP's
``SequentialPlanValidator`` for the verdict and, when the plan is invalid, replays it on UP's
sequential simulator to find the first inapplicable step and which preconditions fail.

Plan text may be written as ``(move a b)`` lines (also ``0: (move a b) [1]`` as Fast Downward /
VAL write them), ``move(a, b)`` lines or ``1. move a b`` lines; ``;`` comments are ignored.
"""

from __future__ import annotations

import re
from typing import Any

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning._up import silence
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.results import PlanStep, ValidationResult

__all__ = ["parse_plan_text", "validate_plan", "validate", "validate_against_pddl", "to_up_plan", "from_up_plan",
           "check_up_plan", "job_validate", "VALIDATOR_NAME"]

VALIDATOR_NAME = "unified-planning SequentialPlanValidator"

_PREFIX = re.compile(r"^\s*(?:step\s*)?\d+(?:\.\d+)?\s*[:.)]\s*", re.I)
_SUFFIX = re.compile(r"\s*\[[^\]]*\]\s*$")
_FUNC = re.compile(r"^([^\s(),]+)\s*\((.*)\)$")
_WORD = re.compile(r"^[^\s(),;]+$")


class _StepError(Exception):
    def __init__(self, index: int, reason: str):
        super().__init__(reason)
        self.index = index
        self.reason = reason


def parse_plan_text(text: str, *, max_steps: int = 100_000) -> list[PlanStep]:
    """Read a plan written one action per line; raises :class:`PDDLError` on an unreadable line."""
    steps: list[PlanStep] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if not line:
            continue
        line = _SUFFIX.sub("", _PREFIX.sub("", line, count=1)).strip().lower()
        if line.startswith("("):
            if not line.endswith(")") or line.count("(") != 1 or line.count(")") != 1:
                raise PDDLError(f"plan line {lineno}: cannot read {raw.strip()[:80]!r}",
                                hint="write one action per line: (move a b), move(a, b) or 1. move a b",
                                details={"line": lineno, "step": len(steps)})
            parts = line[1:-1].split()
        elif m := _FUNC.match(line):
            parts = [m.group(1)] + [a.strip() for a in m.group(2).split(",") if a.strip()]
        else:
            parts = line.split()
        if not parts or not all(_WORD.match(p) for p in parts):
            raise PDDLError(f"plan line {lineno}: cannot read {raw.strip()[:80]!r}",
                            hint="write one action per line: (move a b), move(a, b) or 1. move a b",
                            details={"line": lineno, "step": len(steps)})
        steps.append(PlanStep(index=len(steps), action=parts[0], args=parts[1:]))
        if len(steps) > max_steps:
            raise PDDLError(f"plan has more than {max_steps} steps", details={"limit": max_steps})
    return steps


def _type_name(t: Any) -> str:
    return getattr(t, "name", None) or str(t)


def to_up_plan(problem: Any, steps: list[PlanStep], names: NameMap = NO_NAMES) -> Any:
    """Build a UP ``SequentialPlan`` from steps in original names (``names``: the map back of the
    reader's renames; raises ``_StepError``)."""
    from unified_planning.plans import ActionInstance, SequentialPlan  # heavy (UP): on first use

    actions = []
    for i, st in enumerate(steps):
        cands = [problem.action(n) for n in names.internal_actions(st.action.lower()) if problem.has_action(n)]
        if not cands:
            known = sorted({names.action(a.name) for a in problem.actions})
            raise _StepError(i, f"step {i} {st.text()}: unknown action {st.action!r} (actions: {', '.join(known)})")
        objs = []
        for a in st.args:
            internal = names.internal_object(a.lower())
            if not problem.has_object(internal):
                raise _StepError(i, f"step {i} {st.text()}: unknown object {a!r}")
            objs.append(problem.object(internal))
        chosen = None
        why = ""
        for act in cands:
            if len(act.parameters) != len(objs):
                why = (f"{st.action} takes {len(act.parameters)} argument(s) "
                       f"({', '.join(p.name + ' - ' + _type_name(p.type) for p in act.parameters)}), got {len(objs)}")
                continue
            bad = [(k, p, o) for k, (p, o) in enumerate(zip(act.parameters, objs)) if not p.type.is_compatible(o.type)]
            if bad:
                k, p, o = bad[0]
                why = (f"argument {k + 1} of {st.action} ({p.name}) must be a {names.display(_type_name(p.type))}, "
                       f"but {names.obj(o.name)} is a {names.display(_type_name(o.type))}")
                continue
            chosen = act
            break
        if chosen is None:
            raise _StepError(i, f"step {i} {st.text()}: {why}")
        actions.append(ActionInstance(chosen, tuple(objs)))
    return SequentialPlan(actions, environment=problem.environment)


def from_up_plan(problem: Any, plan: Any, names: NameMap = NO_NAMES) -> list[PlanStep]:
    """UP sequential plan -> steps with the original PDDL names (``names.map_back_action_instance``)."""
    out = []
    for i, ai in enumerate(plan.actions):
        action, args = names.map_back_action_instance(ai)
        out.append(PlanStep(index=i, action=action, args=args))
    return out


def _failed_preconditions(problem: Any, state: Any, ai: Any) -> list:
    """The lifted preconditions of ``ai``'s action, grounded with its parameters, false in ``state``."""
    try:
        subst = dict(zip(ai.action.parameters, ai.actual_parameters))
        em = problem.environment.expression_manager
        conds = [c.substitute({em.ParameterExp(p): v for p, v in subst.items()}) for c in ai.action.preconditions]
        return _failed_conjuncts(problem, state, conds)
    except Exception:
        return []


def _failed_conjuncts(problem: Any, state: Any, goals: list) -> list:
    """Split unsatisfied (and ...) goals into the conjuncts that are false in ``state``."""
    from unified_planning.model.walkers import StateEvaluator  # heavy (UP): on first use

    se = StateEvaluator(problem)
    out = []
    stack = list(reversed(goals))
    while stack:
        g = stack.pop()
        if g.is_and():
            stack.extend(reversed(g.args))
        elif not se.evaluate(g, state).bool_constant_value():
            out.append(g)
    return out


def check_up_plan(problem: Any, up_plan: Any, names: NameMap = NO_NAMES) -> tuple[ValidationResult, dict]:
    """Validate a UP plan: (result, metric evaluations {metric class name: value}); messages in the
    original names (``names``)."""
    # heavy (UP): on first use
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator
    from unified_planning.engines.plan_validator import SequentialPlanValidator

    silence(problem.environment)
    res = SequentialPlanValidator(environment=problem.environment).validate(problem, up_plan)
    metrics = {type(k).__name__: v for k, v in (res.metric_evaluations or {}).items()}
    if res.status.name == "VALID":
        return ValidationResult(valid=True, validator=VALIDATOR_NAME), metrics
    # details: replay on the simulator
    sim = UPSequentialSimulator(problem, error_on_failed_checks=False)
    state = sim.get_initial_state()
    steps = from_up_plan(problem, up_plan, names)
    for i, ai in enumerate(up_plan.actions):
        try:
            unsat, reason = sim.get_unsatisfied_conditions(state, ai)
            why = reason.name.lower().replace("_", " ") if reason is not None else ""
        except Exception:  # e.g. static preconditions simplified to false when grounding
            unsat, reason, why = [], True, "its preconditions can never hold"
        if reason is not None:
            unsat = unsat or _failed_preconditions(problem, state, ai)
            conds = ", ".join(names.display(str(c)) for c in unsat) or why
            return ValidationResult(valid=False, validator=VALIDATOR_NAME, failed_step=i,
                                    reason=f"step {i} {steps[i].text()} is not applicable: unsatisfied "
                                           f"precondition(s): {conds}"), metrics
        new_state = sim.apply_unsafe(state, ai) if hasattr(sim, "apply_unsafe") else sim.apply(state, ai)
        if new_state is None:
            return ValidationResult(valid=False, validator=VALIDATOR_NAME, failed_step=i,
                                    reason=f"step {i} {steps[i].text()} cannot be applied"), metrics
        state = new_state
    goals = [names.display(str(g)) for g in _failed_conjuncts(problem, state, sim.get_unsatisfied_goals(state))]
    if goals:
        return ValidationResult(valid=False, validator=VALIDATOR_NAME, unsatisfied_goals=goals,
                                reason=f"after all {len(steps)} steps, {len(goals)} goal(s) do not hold: "
                                       + ", ".join(goals[:10])), metrics
    return ValidationResult(valid=False, validator=VALIDATOR_NAME,
                            reason=f"invalid plan ({res.reason.name.lower() if res.reason else 'unknown reason'})"), metrics


def validate_plan(problem: Any, plan: list[PlanStep] | str | Any, *, names: NameMap = NO_NAMES) -> ValidationResult:
    """Validate ``plan`` (steps, plan text, or a UP SequentialPlan) on a UP ``problem``; ``names``: the map
    back of the reader's renames (``load_pddl(...).names``), so steps in the user's names are understood.

    Never raises for a bad plan: an unreadable line, unknown action/object, wrong arity or type,
    an inapplicable step (``failed_step``, 0-based) and unmet goals (``unsatisfied_goals``) are all
    reported in the :class:`ValidationResult`.
    """
    if isinstance(plan, str):
        try:
            steps = parse_plan_text(plan)
        except PDDLError as exc:
            return ValidationResult(valid=False, validator=VALIDATOR_NAME, reason=exc.message,
                                    failed_step=exc.details.get("step"))
    elif isinstance(plan, (list, tuple)):
        steps = [s if isinstance(s, PlanStep) else PlanStep.model_validate(s) for s in plan]
    else:
        return check_up_plan(problem, plan, names)[0]
    try:
        up_plan = to_up_plan(problem, steps, names)
    except _StepError as exc:
        return ValidationResult(valid=False, validator=VALIDATOR_NAME, failed_step=exc.index, reason=exc.reason)
    return check_up_plan(problem, up_plan, names)[0]


validate = validate_plan


def validate_against_pddl(domain_text: str | bytes, problem_text: str | bytes, plan: list[PlanStep] | str, *,
                          max_bytes: int | None = None) -> ValidationResult:
    """Parse ground-truth PDDL (normalised like :func:`~tapas_mcp.planning.pddl_io.load_pddl`) and validate ``plan`` on it.

    For the LLM+P tyreworld benchmark pass ``domain_validation.pddl`` to follow LLM+P's VAL
    protocol; ``domain.pddl`` works too and is stricter (it also checks the ``(have <tool>)`` facts).
    """
    parsed = load_pddl(domain_text, problem_text, max_bytes=max_bytes or DEFAULT_MAX_BYTES)
    return validate_plan(parsed.problem, plan, names=parsed.names)


def job_validate(payload: dict) -> dict:
    """Sandbox job ``validate``: ``{"domain", "problem", "plan": [PlanStep json] | str}`` ->
    ``ValidationResult`` json, or ``{"error": ErrorInfo json}`` for bad PDDL."""
    try:
        parsed = load_pddl(payload["domain"], payload["problem"],
                           max_bytes=int(payload.get("max_bytes") or DEFAULT_MAX_BYTES))
    except PDDLError as exc:
        return {"error": exc.to_info().model_dump(mode="json")}
    plan = payload.get("plan")
    if not isinstance(plan, str):
        try:
            plan = [PlanStep.model_validate(s) for s in (plan or [])]
        except Exception as exc:  # pydantic ValidationError
            return ValidationResult(valid=False, validator=VALIDATOR_NAME,
                                    reason=f"the plan is not a list of steps: {str(exc)[:300]}").model_dump(mode="json")
    return validate_plan(parsed.problem, plan, names=parsed.names).model_dump(mode="json")
