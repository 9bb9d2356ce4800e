"""Build a Unified Planning problem from the three code parts, check it, summarise it, export PDDL.

Pure functions on UP objects, run in-process: the caller (the sandbox job ``build_model``) provides
isolation and captures what the code prints. Conventions for the code parts are in
``docs/CONTRACTS.md``: ``domain`` -> ``initial_state`` -> ``goal`` run in ONE namespace and leave a
``unified_planning.model.Problem`` in the variable ``problem``.

This package runs the parts (:func:`exec_parts`); its modules: :mod:`.lint` (the parts as Python:
lint, runtime exceptions with hints), :mod:`.checks` (the built problem's structure),
:mod:`.summary` (``ModelSummary``, PDDL export), :mod:`.common` (warnings, UP expression parts).

Issue severity
--------------
:class:`~tapas_mcp.results.CodeIssue` has no severity field. Non-blocking findings (e.g. "the goal
already holds in the initial state", "objects belong in the initial_state part") are reported as
issues whose ``message`` starts with :data:`WARNING_PREFIX` (``"warning: "``). Use
:func:`.common.is_warning` / :func:`.common.blocking_issues`; ``ModelBuild.ok`` is true when no *blocking* issue was
found (warnings allowed).

What is checked
---------------
* per part: syntax; a light lint for Python ``and``/``or``/``not``/``==``/``!=`` inside UP expression
  calls (``add_precondition``, ``add_goal``, ``And`` ...), which silently build the wrong condition;
  runtime exceptions with hints for the common UP mistakes;
* the result: ``problem`` exists and is a ``Problem`` (a later part rebinding it is a warning);
* :func:`.checks.check_problem`: declared fluents/objects/types, at least one action+fluent / object / goal
  depending on the stage, numeric fluents initialised, constant true/false conditions, goal already
  true (warning), PDDL name clashes (warning) and a trial PDDL export.

Where an issue's ``part`` points
--------------------------------
Runtime errors point at the part that raised (``line`` is the line in THAT part). Structural issues
point at the part where the fix belongs: an undeclared fluent -> ``domain`` (add it with
``problem.add_fluent``) even when it is used by the goal; an undeclared object -> ``initial_state``
(add it with ``problem.add_object``); a missing or constant goal -> ``goal``.
"""

from __future__ import annotations

import builtins
import logging
import time
import warnings
from typing import Any

# UP is imported eagerly: the sandbox preloads this package in its zygote, and after hardening a
# child may no longer read files, so nothing may be imported lazily on the job path.
import unified_planning.model.walkers  # noqa: F401  (StateEvaluator)
from unified_planning.model import Problem as _UPProblem

from tapas_mcp.planning._up import quiet_env
from tapas_mcp.planning.model.checks import check
from tapas_mcp.planning.model.common import WARNING_PREFIX, blocking_issues, cut_text, source_line
from tapas_mcp.planning.model.lint import lint, runtime_issue
from tapas_mcp.planning.model.summary import summarize
from tapas_mcp.results import STAGES, CodePart, CodeIssue, ModelBuild, Stage

__all__ = ["exec_parts", "job_build_model"]

log = logging.getLogger(__name__)


def exec_parts(parts: list[CodePart], stage: Stage, *, namespace: dict[str, Any] | None = None) -> ModelBuild:
    """Run the code parts (domain -> initial_state -> goal, up to ``stage``) in one namespace.

    Each part is compiled separately (filename ``"<domain>"`` etc.) so runtime errors are reported
    with the line in that part. Parts beyond ``stage`` are ignored; a missing required part is an
    issue. On success the variable ``problem`` must be a UP ``Problem``; it is then checked
    (:func:`check_problem`), summarised (:func:`summarize`) and exported to PDDL (:func:`to_pddl`).

    ``namespace`` lets the caller supply the globals dict (default: a fresh one with the normal
    builtins). Output printed by the code is not captured here.
    """
    t0 = time.perf_counter()
    quiet_env()
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, not {stage!r}")
    wanted = STAGES[: STAGES.index(stage) + 1]
    issues: list[CodeIssue] = []

    by_stage: dict[str, CodePart] = {}
    for p in parts:
        p = p if isinstance(p, CodePart) else CodePart.model_validate(p)
        if p.stage not in wanted:
            continue
        if p.stage in by_stage:
            issues.append(CodeIssue(part=p.stage, kind="structure",
                                    message=f"the {p.stage} part was given more than once",
                                    hint="send exactly one code string per part"))
        by_stage[p.stage] = p
    for st in wanted:
        if st not in by_stage:
            issues.append(CodeIssue(
                part=st, kind="structure", message=f"the {st} part is missing (needed to build up to stage '{stage}')",
                hint={"domain": "write the domain code: types, fluents, actions and problem = Problem(...)",
                      "initial_state": "write the initial_state code: problem.add_object(...) and problem.set_initial_value(...)",
                      "goal": "write the goal code: problem.add_goal(...)"}[st]))
    if issues:
        return ModelBuild(ok=False, stage=stage, issues=issues, elapsed_s=time.perf_counter() - t0)

    ns: dict[str, Any] = namespace if namespace is not None else {"__name__": "__tapas_model__",
                                                                  "__builtins__": builtins}
    failed = False
    owner: dict[str, Any] = {}  # part -> the `problem` object after that part ran
    for st in wanted:
        code = by_stage[st].code
        try:
            compiled = compile(code, f"<{st}>", "exec", dont_inherit=True)
        except SyntaxError as exc:
            issues.append(CodeIssue(
                part=st, kind="syntax", line=exc.lineno, col=exc.offset,
                source_line=(exc.text or "").strip() or source_line(code, exc.lineno),
                exception_type=type(exc).__name__, message=f"{type(exc).__name__}: {exc.msg}",
                hint="fix the Python syntax of this part"))
            failed = True
            break
        issues.extend(lint(code, st))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                exec(compiled, ns)
            except (Exception, SystemExit) as exc:  # noqa: BLE001 - user code: every error is feedback
                issues.append(runtime_issue(exc, st, code, ns))
                failed = True
        for w in caught[:5]:
            line = w.lineno if w.filename == f"<{st}>" else None
            issues.append(CodeIssue(part=st, kind="runtime", line=line, source_line=source_line(code, line),
                                    exception_type=w.category.__name__,
                                    message=f"{WARNING_PREFIX}{w.category.__name__}: {cut_text(str(w.message))}"))
        owner[st] = ns.get("problem")
        if failed:
            break

    problem = ns.get("problem")
    summary = domain_pddl = problem_pddl = None
    Problem = _UPProblem
    if "problem" not in ns:
        if not failed:
            issues.append(CodeIssue(
                part="domain", kind="output", message="the code did not define the variable `problem`",
                hint="the domain part must contain problem = Problem('name') and add the fluents and actions to it"))
    elif not isinstance(problem, Problem):
        culprit = next((st for st in wanted if st in owner and owner[st] is problem), "domain")
        issues.append(CodeIssue(
            part=culprit, kind="output",
            message=f"`problem` is a {type(problem).__name__}, not a unified_planning Problem",
            hint="assign problem = Problem('name') once in the domain part and never rebind the name"))
    else:
        # A later part replacing the domain's Problem object throws the domain away: common LLM mistake.
        first = owner.get("domain")
        for st in wanted[1:]:
            if st in owner and owner[st] is not first and isinstance(first, Problem):
                issues.append(CodeIssue(
                    part=st, kind="structure",
                    message=f"{WARNING_PREFIX}the {st} part created a new Problem and rebound `problem`; "
                            "fluents and actions added by the domain part are not in it unless re-added",
                    hint="do not write `problem = Problem(...)` outside the domain part; keep adding to the existing problem"))
                break
        try:
            summary = summarize(problem)
        except Exception as exc:  # noqa: BLE001
            log.warning("summarize failed: %r", exc)
            issues.append(CodeIssue(part="combined", kind="output",
                                    message=f"could not summarise the problem: {type(exc).__name__}: {exc}"))
        if not failed:
            s_issues, pddl = check(problem, stage)
            issues.extend(s_issues)
            if pddl is not None:
                domain_pddl, problem_pddl = pddl

    ok = not blocking_issues(issues)
    return ModelBuild(ok=ok, stage=stage, issues=issues, summary=summary, domain_pddl=domain_pddl,
                      problem_pddl=problem_pddl, elapsed_s=round(time.perf_counter() - t0, 4))


def job_build_model(payload: dict) -> dict:
    """Sandbox job handler: ``{"parts": [CodePart json], "stage": Stage}`` -> ``ModelBuild`` json."""
    parts = [CodePart.model_validate(p) for p in payload.get("parts", [])]
    return exec_parts(parts, payload.get("stage", "goal")).model_dump(mode="json")


_WARM_UP_DOMAIN = """\
from unified_planning.shortcuts import *
T = UserType("T")
p_ = Fluent("p_", BoolType(), t=T)
n_ = Fluent("n_", IntType(0, 9), t=T)
a = InstantaneousAction("a", t=T)
a.add_precondition(Not(p_(a.parameter("t"))))
a.add_precondition(GE(n_(a.parameter("t")), 1))
a.add_effect(p_(a.parameter("t")), True)
a.add_decrease_effect(n_(a.parameter("t")), 1)
problem = Problem("warm_up")
problem.add_fluent(p_, default_initial_value=False)
problem.add_fluent(n_, default_initial_value=0)
problem.add_action(a)
"""


def _warm_up() -> None:
    """Run every code path once (exec, lint, checks, goal evaluation, summary, PDDL, error mapping)
    so that all lazily imported UP/stdlib modules are loaded before the sandbox hardens."""
    try:
        good = [CodePart(stage="domain", code=_WARM_UP_DOMAIN),
                CodePart(stage="initial_state", code='o = Object("o", T)\nproblem.add_object(o)\n'
                                                     'problem.set_initial_value(n_(o), 2)\n'),
                CodePart(stage="goal", code="problem.add_goal(And(p_(o), Exists(p_(v), v := Variable('v', T))))\n"
                                            "problem.add_goal(Not(p_(o)) and p_(o))\n")]
        exec_parts(good, "goal")
        exec_parts([CodePart(stage="domain", code=_WARM_UP_DOMAIN + "problem.nope\nundefined_name\n")], "domain")
    except Exception as exc:  # pragma: no cover - warm-up is best effort
        log.debug("planning.model warm-up failed: %r", exc)


_warm_up()
