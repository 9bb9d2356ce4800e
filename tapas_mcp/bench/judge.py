"""The judge: one plan of a generated model against a ground-truth domain and problem.

Names -> structure -> steps. The plan is renamed into the ground truth's vocabulary by names and,
where objects match no name, by the generated problem's facts (:func:`tapas_mcp.planning.mapping.plans.map_plan`);
each candidate renaming is validated in the ground truth. When no renaming fits the ground
truth's signatures, or none validates, the steps are matched one by one
(:func:`tapas_mcp.planning.mapping.steps.correspond`) and the completed ground-truth plan is validated the
same way. Categories: ``ok`` (a renamed or completed plan is valid in the ground truth),
``invalid_plan`` (renamed, it fails the validator; or no completion of its steps reaches the goal),
``unmappable`` (its objects or actions have no ground-truth counterpart), ``budget`` (the step
search hit its bound before deciding: not judged).

Used by ``bench llmp`` (its records), ``bench llmp --rejudge`` and ``bench judge``; the validator is
passed in (the sandboxed one of the runtime).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import tempfile
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from tapas_mcp.bench.common import BenchError, bench_settings, open_runtime
from tapas_mcp.bench.llmp.dataset import Dataset, check_domains, default_data_dir
from tapas_mcp.errors import PDDLError, TapasError
from tapas_mcp.planning import api
from tapas_mcp.planning.mapping.facts import facts_from_pddl, ground_truth_info
from tapas_mcp.planning.mapping.plans import map_plan, unnamed_objects
from tapas_mcp.planning.mapping.steps import GroundModel, Unsupported, correspond
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.validate import parse_plan_text
from tapas_mcp.results import STAGES, CodePart, PlanStep, ValidationResult

__all__ = ["GroundTruth", "VERDICTS", "judge_plan", "main"]

PROG = "tapas-mcp bench judge"
VERDICTS = ("ok", "invalid_plan", "unmappable", "budget")

Validate = Callable[[str, str, list[PlanStep]], Awaitable[ValidationResult]]
GeneratedPDDL = Callable[[], Awaitable[tuple[str, str]]]


class GroundTruth:
    """A ground-truth domain + problem (``validation_domain``: what the validator gets instead of
    ``domain``, as tyreworld's ``domain_validation.pddl``); parsed once, on first use."""

    def __init__(self, domain: str, problem: str, validation_domain: str | None = None) -> None:
        self.domain, self.problem, self.validation_domain = domain, problem, validation_domain
        self._info: Any = None
        self._model: Any = None

    @property
    def vdomain(self) -> str:
        return self.validation_domain or self.domain

    @property
    def info(self) -> Any:
        if self._info is None:
            self._info = ground_truth_info(self.domain, self.problem)
        return self._info

    def model(self) -> Any:
        """The grounded STRIPS view of the validator's domain (raises ``mapping.steps.Unsupported``)."""
        if self._model is None:
            parsed = load_pddl(self.vdomain, self.problem)
            self._model = GroundModel(parsed.problem, parsed.names)
        return self._model


def _validation(v: ValidationResult, gt: GroundTruth) -> dict[str, Any]:
    return {"valid": bool(v.valid), "validator": v.validator, "reason": v.reason, "failed_step": v.failed_step,
            "unsatisfied_goals": list(v.unsatisfied_goals)[:20],
            "domain": "domain_validation.pddl" if gt.validation_domain else "domain.pddl"}


def _invalid(v: ValidationResult, steps: list[PlanStep]) -> dict[str, Any]:
    failure: dict[str, Any] = {"category": "invalid_plan", "detail": v.reason}
    if v.failed_step is not None and v.failed_step < len(steps):
        failure["first_failing_step"] = f"{v.failed_step}: {steps[v.failed_step].text()}"
    if v.unsatisfied_goals:
        failure["unmet_goals"] = list(v.unsatisfied_goals)[:20]
    return failure


async def judge_plan(plan: list[PlanStep], gt: GroundTruth, *, validate: Validate,
                     generated_pddl: GeneratedPDDL | None = None) -> dict[str, Any]:
    """The verdict on ``plan`` (generated names) as record fields: ``category``, ``reason``,
    ``method`` (names | structure | steps), ``mapping``, ``mapped_plan``, ``validation``,
    ``mapping_candidates_tried``, ``failure`` (unless ok) and ``steps`` (when the step search ran).

    ``generated_pddl``: the generated model as PDDL (domain, problem), asked for only when some
    plan object matches no ground-truth name (the structural object mapping needs its facts)."""
    generated, unread = None, None
    if generated_pddl is not None and unnamed_objects(plan, gt.info):
        d, p = await generated_pddl()
        try:
            generated = facts_from_pddl(d, p)
        except PDDLError as exc:  # judged by names (and steps) only; the record says why
            unread = f"the generated model's PDDL does not read ({exc.message})"
    candidates = map_plan(plan, gt.info, generated=generated)
    if unread is not None and not candidates[0].ok:
        candidates[0].reason = f"{candidates[0].reason}; {unread}"
    out: dict[str, Any] = {"mapping_candidates_tried": 0, "method": None, "mapping": candidates[0].describe(),
                           "validation": None}
    named: tuple[Any, ValidationResult] | None = None
    if candidates[0].ok:
        for i, cand in enumerate(candidates, 1):
            v = await validate(gt.vdomain, gt.problem, cand.steps)
            out["mapping_candidates_tried"] = i
            if named is None or v.valid:
                named = (cand, v)
            if v.valid:
                break
        cand, v = named
        if v.valid:
            return await _verdict_ok(out, gt, cand.steps, v, cand.method, cand.describe(), validate)
    # the renaming does not fit or is not valid: match the steps
    first = candidates[0]
    try:
        steps = correspond(gt.model(), plan, first.objects, dropped=set(first.dropped))
    except Unsupported as exc:
        steps = None
        out["steps"] = {"method": "steps", "verdict": "not_run", "reason": f"not simulated: {exc}"}
    if steps is not None:
        out["steps"] = steps.describe(per_step=False)
    if steps is not None and steps.verdict == "ok":
        v = await validate(gt.vdomain, gt.problem, steps.steps)
        mapping = {**{k: w for k, w in first.describe().items() if k != "actions"}, **steps.describe(),
                   "objects": {k: w for k, w in first.objects.items() if k != w}}
        if v.valid:
            return await _verdict_ok(out, gt, steps.steps, v, "steps", mapping, validate)
        # the simulation and the validator disagree: the validator decides
        out.update(category="invalid_plan", method="steps", mapping=mapping, validation=_validation(v, gt),
                   mapped_plan=[s.text() for s in steps.steps][:200], reason=v.reason,
                   failure=_invalid(v, steps.steps))
        return out
    if steps is not None and steps.verdict == "budget":
        out.update(category="budget", reason=steps.reason, failure={"category": "budget", "detail": steps.reason})
        return out
    if named is not None:  # renamed, validated and invalid; no completion of the steps is valid either
        cand, v = named
        out.update(category="invalid_plan", method=cand.method, mapping=cand.describe(), reason=v.reason,
                   mapped_plan=[s.text() for s in cand.steps][:200], validation=_validation(v, gt),
                   failure=_invalid(v, cand.steps))
        return out
    if steps is not None and steps.verdict == "invalid_plan":
        failure: dict[str, Any] = {"category": "invalid_plan", "detail": steps.reason,
                                   "names_mapping": first.reason}
        if steps.unmet_goals:
            failure["unmet_goals"] = steps.unmet_goals
        out.update(category="invalid_plan", method="steps", reason=steps.reason, failure=failure)
        return out
    why = first.reason if steps is None or steps.reason is None else f"{first.reason}; steps: {steps.reason}"
    out.update(category="unmappable", reason=why, failure={"category": "unmappable", "detail": why})
    return out


async def _verdict_ok(out: dict[str, Any], gt: GroundTruth, steps: list[PlanStep], v: ValidationResult, method: str,
                      mapping: dict[str, Any], validate: Validate) -> dict[str, Any]:
    out.update(category="ok", reason=None, method=method, mapping=mapping, validation=_validation(v, gt),
               mapped_plan=[s.text() for s in steps][:200])
    if gt.validation_domain is not None:
        strict = await validate(gt.domain, gt.problem, steps)
        out["validation"]["strict_domain_pddl_valid"] = bool(strict.valid)
    return out


# ------------------------------------------------------------------------------------ command line


def _plan_steps(raw: Any) -> list[PlanStep]:
    """PLAN.json: the ``plan`` list ``solve`` returns (``[{"action", "args"}]``), or a solve result
    with a ``plan`` field, or a list of ``"action(a, b)"`` / ``"(action a b)"`` texts."""
    if isinstance(raw, dict) and "plan" in raw:
        raw = raw["plan"]
    if not isinstance(raw, list):
        raise BenchError("PLAN.json must hold a list of steps (the 'plan' that solve returns)")
    out = []
    for i, s in enumerate(raw):
        if isinstance(s, dict) and isinstance(s.get("action"), str):
            args = s.get("args") or []
            if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
                raise BenchError(f"PLAN.json step {i}: 'args' must be a list of object names")
            out.append(PlanStep(index=i, action=s["action"], args=list(args)))
        elif isinstance(s, str):
            try:
                parsed = parse_plan_text(s)
            except PDDLError as exc:
                raise BenchError(f"PLAN.json step {i}: {exc.message}", hint=exc.hint) from None
            if len(parsed) != 1:
                raise BenchError(f"PLAN.json step {i}: {s!r} is not one action")
            out.append(parsed[0].model_copy(update={"index": i}))
        else:
            raise BenchError(f"PLAN.json step {i}: expected {{'action': ..., 'args': [...]}} or 'action(a, b)'")
    return out


def _read_json(path: str, what: str) -> Any:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise BenchError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise BenchError(f"{what} {path} is not JSON: {exc}") from None


def _model_parts(model: Any) -> dict[str, str]:
    keys = ("domain", "initial_state", "goal")
    if not isinstance(model, dict):
        raise BenchError("MODEL.json must be an object {\"domain\": code, \"initial_state\": code, \"goal\": code}")
    if "domain_pddl" in model or "problem_pddl" in model:
        keys = ("domain_pddl", "problem_pddl")
    bad = [k for k in keys if not isinstance(model.get(k), str) or not model[k].strip()]
    if bad:
        raise BenchError(f"MODEL.json lacks {', '.join(bad)} (a non-empty string each)",
                         hint="{\"domain\": code, \"initial_state\": code, \"goal\": code} (UP code as the workspace "
                              "stores it), or {\"domain_pddl\": ..., \"problem_pddl\": ...}; PDDL text in "
                              "\"domain\" and \"initial_state\" (with \"goal\" empty) is accepted too")
    return {k: model[k] for k in keys}


def _is_pddl(text: str) -> bool:
    return text.lstrip().startswith("(") or text.lstrip().startswith(";")


async def _judge_files(args: Any) -> dict[str, Any]:
    data = Dataset(args.data)
    check_domains(data, [args.domain])
    digits = str(args.problem).strip().lstrip("pP")
    n = int(digits) if digits.isdigit() else -1
    if n not in data.problems(args.domain):
        raise BenchError(f"{args.domain} has no problem {args.problem}",
                         hint="it has " + ", ".join(f"p{x:02d}" for x in data.problems(args.domain)))
    plan = _plan_steps(_read_json(args.plan, "PLAN.json"))
    raw_model = _read_json(args.model, "MODEL.json")
    if isinstance(raw_model, dict) and isinstance(raw_model.get("domain"), str) and _is_pddl(raw_model["domain"]):
        raw_model = {"domain_pddl": raw_model["domain"], "problem_pddl": raw_model.get("initial_state") or ""}
    parts = _model_parts(raw_model)
    gt = GroundTruth(data.domain_pddl(args.domain), data.problem_pddl(args.domain, n),
                     data.validation_domain_pddl(args.domain))
    with tempfile.TemporaryDirectory(prefix="tapas-bench-judge-") as home, open_runtime(home) as rt:
        async def validate(d: str, p: str, steps: list[PlanStep]) -> ValidationResult:
            return await api.validate_pddl(rt.pool, rt.settings, d, p, steps)

        async def generated() -> tuple[str, str]:
            if "domain_pddl" in parts:
                return parts["domain_pddl"], parts["problem_pddl"]
            build = await api.build_model(rt.pool, rt.settings,
                                          [CodePart(stage=s, code=parts[s]) for s in STAGES], "goal")
            if not build.ok:
                first = build.issues[0].message if build.issues else "unknown error"
                raise BenchError(f"MODEL.json does not build: {first}")
            return build.domain_pddl or "", build.problem_pddl or ""

        out = await judge_plan(plan, gt, validate=validate, generated_pddl=generated)
    return {"verdict": out["category"], "domain": args.domain, "problem": n, "plan_length": len(plan), **out}


def main(argv: list[str] | None = None) -> int:
    """``tapas-mcp bench judge``: judge one plan of any model against an LLM+P-layout ground truth (no LLM)."""
    ap = argparse.ArgumentParser(prog=PROG, description=main.__doc__ + " Verdicts: " + ", ".join(VERDICTS) + ".")
    ap.add_argument("--data", default=None, help="LLM+P-layout data directory (as bench llmp --data)")
    ap.add_argument("--domain", required=True, help="domain folder name, e.g. barman")
    ap.add_argument("--problem", required=True, help="problem, e.g. p01 or 1")
    ap.add_argument("--model", required=True, metavar="MODEL.json",
                    help='{"domain": code, "initial_state": code, "goal": code} (UP code; PDDL accepted too)')
    ap.add_argument("--plan", required=True, metavar="PLAN.json", help="the 'plan' list that solve returns")
    ap.add_argument("--json", action="store_true", help="print the whole verdict as JSON")
    args = ap.parse_args(argv)
    try:
        args.data = args.data or str(default_data_dir(bench_settings().llmp_data))
        got = asyncio.run(_judge_files(args))
    except BenchError as exc:
        return exc.report(PROG)
    except TapasError as exc:  # e.g. the validator refused the files: nothing was judged
        return BenchError(f"{exc.code}: {exc.message}", hint=exc.hint).report(PROG)
    if args.json:
        print(json.dumps(got, indent=1))
    else:
        print(f"{got['verdict']}  {args.domain} p{got['problem']:02d}  ({got['plan_length']} steps, method "
              f"{got.get('method') or '-'})" + (f": {got['reason']}" if got.get("reason") else ""))
        print(json.dumps({"mapping": got.get("mapping"), "mapped_plan": got.get("mapped_plan")}, indent=1))
    return 0
