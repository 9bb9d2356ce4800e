"""Ground truth of the LLM+P benchmark: every one of the 7 x 20 problems parses, solves, and its plan
(in the ORIGINAL PDDL names) validates against the original ground-truth domain and problem.

Every problem goes through the product's own ``solve`` path (``tapas_mcp.ops.planning_ops.solve``:
workspace store -> PDDL parsed in the sandbox -> planner worker forked from a warm zygote, wall-clock
kill -> validation), with ``planner="auto"`` for every domain; the plan is then checked again, in
this process, against the original files.

Tyreworld plans are checked twice: against ``domain.pddl`` (what the planner got; stricter: the
``(have <tool>)`` conditions) and against ``domain_validation.pddl`` (what LLM+P gave to VAL).

Floortile (IPC 2011 instances, dead ends) is hard for Fast Downward's lama-first (p04 > 2 min;
A*/LM-cut: p04 > 60 s). ``auto`` therefore races lama-first with an eager best-first search ordered
by h^max (ties by g + h^FF, ``fast-downward-hmax``) once lama-first has run for 3 s; that solves all
20 (p20, the largest, in ~45 s). Timings per domain are printed at the end.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections import defaultdict

import pytest

import asyncio

from tapas_mcp.config import load_settings
from tapas_mcp.ops import planning_ops
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem
from tapas_mcp.planning.validate import validate_against_pddl, validate_plan

pytestmark = pytest.mark.slow

DOMAINS = ["barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld"]
CASES = [(d, i) for d in DOMAINS for i in range(1, 21)]

TIMEOUT_S = 150.0

_TIMES: dict[str, list[float]] = defaultdict(list)


@pytest.fixture(scope="module", autouse=True)
def _report_times(request):
    t0 = time.monotonic()
    yield
    lines = [f"LLM+P ground truth: {sum(len(v) for v in _TIMES.values())} problems in {time.monotonic() - t0:.1f} s"]
    for d in DOMAINS:
        if _TIMES.get(d):
            ts = _TIMES[d]
            lines.append(f"  {d:12s} {len(ts):2d} problems  {sum(ts):7.1f} s  (max {max(ts):5.1f} s)")
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled() if capman else contextlib.nullcontext():
        sys.stderr.write("\n" + "\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def runtime(tmp_path_factory):
    rt = Runtime.open(load_settings(env={}, home=str(tmp_path_factory.mktemp("gt-home")), sandbox_workers=2))
    yield rt
    rt.close()


@pytest.fixture(scope="module")
def domains(llmp_dir):
    return {d: (llmp_dir / d / "domain.pddl").read_text() for d in DOMAINS}


@pytest.mark.parametrize("domain,num", CASES, ids=[f"{d}-p{i:02d}" for d, i in CASES])
def test_ground_truth(domain, num, domains, llmp_dir, runtime):
    t0 = time.monotonic()
    problem_text = (llmp_dir / domain / "problems" / f"p{num:02d}.pddl").read_text()
    outcome = asyncio.run(planning_ops.solve(runtime, domain_pddl=domains[domain], problem_pddl=problem_text,
                                             planner="auto", timeout_s=TIMEOUT_S))
    res = outcome.result
    assert res.status == "solved", (res.status, res.message, res.error)
    assert outcome.source == "pddl" and outcome.plan_id is not None
    parsed = load_pddl(domains[domain], problem_text)
    assert res.validation is not None and res.validation.valid, res.validation
    # the plan as text in the ORIGINAL names, against the ground truth parsed from the original files
    plan_text = "\n".join(f"({s.action} {' '.join(s.args)})" for s in res.plan)
    v = validate_plan(parsed.problem, plan_text, names=parsed.names)
    assert v.valid, v
    if domain == "tyreworld":
        v2 = validate_against_pddl((llmp_dir / domain / "domain_validation.pddl").read_text(), problem_text, res.plan)
        assert v2.valid, v2
    if (domain, num) in {("blocksworld", 1), ("grippers", 1), ("grippers", 20)}:
        assert res.plan == []  # README anomaly 3: the goal holds initially
    _TIMES[domain].append(time.monotonic() - t0)


def test_tyreworld_two_domains(llmp_dir):
    """Why plans are made on domain.pddl (constants declared) and checked on both: domain.pddl is
    stricter. A plan that never fetches the wrench is accepted by domain_validation.pddl (which
    dropped the (have <tool>) conditions) but rejected by domain.pddl."""
    d = llmp_dir / "tyreworld"
    dom, dom_val = (d / "domain.pddl").read_text(), (d / "domain_validation.pddl").read_text()
    prob = (d / "problems" / "p01.pddl").read_text()
    res = solve_problem(load_pddl(dom, prob).problem, timeout_s=60)
    assert res.status == "solved"
    texts = [s.text() for s in res.plan]
    assert "fetch(wrench, boot)" in texts
    lazy = [s for s in res.plan if "wrench" not in s.args]
    assert validate_against_pddl(dom_val, prob, lazy).valid
    strict = validate_against_pddl(dom, prob, lazy)
    assert strict.valid is False and "have(wrench)" in strict.reason
