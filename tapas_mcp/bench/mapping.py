"""``tapas-mcp bench mapping``: how fast the mapping library judges (no LLM, no sandbox).

Two figures, on the LLM+P ground truths: the structural object mapper
(:func:`tapas_mcp.planning.mapping.plans.map_plan` with the generated facts) on every problem with
many objects, each renamed to a name that shares nothing with the original (:func:`measure`;
target <= 1 s at 40 objects); and the whole judgement of reshaped ground-truth plans, whose actions
have another shape than the ground truth's, through step correspondence (:func:`measure_steps`;
an ~80-step barman and a ~100-step termes plan, target <= 2 s p95 per judgement). The library
itself lives in :mod:`tapas_mcp.planning.mapping`.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import statistics
import sys
import time
from typing import Any

from tapas_mcp.bench.common import BenchError, bench_settings
from tapas_mcp.bench.judge import GroundTruth, judge_plan
from tapas_mcp.bench.llmp.dataset import Dataset, default_data_dir
from tapas_mcp.planning.mapping.facts import facts_from_pddl, ground_truth_info
from tapas_mcp.planning.mapping.info import GroundTruthInfo, ProblemFacts
from tapas_mcp.planning.mapping.plans import map_plan
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem
from tapas_mcp.planning.validate import validate_against_pddl
from tapas_mcp.results import PlanStep

__all__ = ["MEASURE_CASES", "main", "measure", "measure_steps"]


def _renamed_case(gt: GroundTruthInfo, *, predicates: bool, seed: int = 0) -> tuple[list[PlanStep], ProblemFacts, dict[str, str]]:
    """A model-like formulation of a ground-truth problem for timing: every object renamed to a
    name that shares nothing with the original (and, with ``predicates``, every predicate renamed
    ``is_<name>`` with binary arguments reversed); a pseudo-plan that uses every object once
    (type-consistent arguments, not a valid plan: the mapper does not look at validity)."""
    rnd = random.Random(seed)
    facts = gt.facts or ProblemFacts()
    names = sorted(facts.objects)
    shuffled = names[:]
    rnd.shuffle(shuffled)
    new = {o: f"thing{i:03d}x" for i, o in enumerate(shuffled)}

    def pred(a: list[str]) -> list[str]:
        args = [new.get(x, x) for x in a[1:]]
        if predicates:
            return [f"is_{a[0]}", *(args[::-1] if len(args) == 2 else args)]
        return [a[0], *args]

    gen = ProblemFacts(objects={new[o]: t for o, t in facts.objects.items()}, parents=facts.parents,
                       init=[pred(a) for a in facts.init], goal=[pred(a) for a in facts.goal])
    low = {o.lower(): o for o in gt.objects}
    steps: list[PlanStep] = []
    for o in names:
        for action, alts in sorted(gt.actions.items()):
            types = alts[0]
            slot = next((j for j, t in enumerate(types) if gt.fits(low.get(o, o), t)), None)
            if slot is None:
                continue
            args = []
            for j, t in enumerate(types):
                pick = o if j == slot else next((x for x in names if gt.fits(low.get(x, x), t)), None)
                args.append(new.get(pick, pick) if pick else o)
            steps.append(PlanStep(index=len(steps), action=action, args=args))
            break
    return steps, gen, {v: low.get(k, k) for k, v in new.items()}


def measure(data_dir: str | None = None, *, min_objects: int = 20, out: Any = None) -> list[dict[str, Any]]:
    """Time :func:`map_plan` by structure on every LLM+P problem with ``min_objects`` or more
    objects (all of them renamed); prints one line per problem and returns the rows."""
    out = out or sys.stdout
    data = Dataset(data_dir or default_data_dir())
    rows = []
    for d in data.domain_names():
        for n in data.problems(d):
            dom, prob = data.domain_pddl(d), data.problem_pddl(d, n)
            if len(facts_from_pddl(dom, prob).objects) < min_objects:
                continue
            gt = ground_truth_info(dom, prob)
            for preds in (False, True):
                steps, gen, truth = _renamed_case(gt, predicates=preds)
                t0 = time.perf_counter()
                got = map_plan(steps, gt, generated=gen)
                dt = time.perf_counter() - t0
                m = got[0]
                same = sum(1 for k, v in m.objects.items() if truth.get(k) == v) if m.ok else 0
                row = {"domain": d, "problem": n, "objects": len(gen.objects), "renamed_predicates": preds,
                       "seconds": round(dt, 4), "ok": m.ok, "facts_matched": m.facts_matched,
                       "objects_as_original": f"{same}/{len(m.objects) if m.ok else len(truth)}"}
                rows.append(row)
                print(f"{d:12s} p{n:02d} {row['objects']:3d} objects  predicates "
                      f"{'renamed' if preds else 'kept   '}  {dt * 1000:7.1f} ms  facts {m.facts_matched}  "
                      f"objects as the original {row['objects_as_original']}", file=out)
    if rows:
        worst = max(rows, key=lambda r: r["seconds"])
        big = [r for r in rows if r["objects"] >= 40]
        print(f"{len(rows)} cases; slowest {worst['seconds'] * 1000:.0f} ms ({worst['domain']} p{worst['problem']:02d}, "
              f"{worst['objects']} objects); 40+ objects: max "
              f"{max((r['seconds'] for r in big), default=0) * 1000:.0f} ms over {len(big)} cases (target <= 1000 ms)",
              file=out)
    return rows


def main(argv: list[str] | None = None) -> int:
    """``tapas-mcp bench mapping``: the structural mapper's time per problem (target <= 1 s at 40 objects)
    and the step correspondence's time per judgement of an ~80-step barman and ~100-step termes
    plan (target <= 2 s p95)."""
    ap = argparse.ArgumentParser(prog="tapas-mcp bench mapping", description=main.__doc__)
    ap.add_argument("--data", default=None, help="LLM+P data directory (as bench llmp --data)")
    ap.add_argument("--min-objects", type=int, default=20, help="only problems with at least this many objects")
    ap.add_argument("--only", choices=("structure", "steps"), default=None,
                    help="only the structural mapper's figures, or only the step correspondence's (default: both)")
    ap.add_argument("--repeat", type=int, default=5, help="judgements per step-correspondence case (default 5)")
    args = ap.parse_args(argv)
    try:
        data = args.data or str(default_data_dir(bench_settings().llmp_data))
        if args.only != "steps":
            measure(data, min_objects=args.min_objects)
        if args.only != "structure":
            measure_steps(data, repeat=max(1, args.repeat))
    except BenchError as exc:
        return exc.report("tapas-mcp bench mapping")
    return 0


#: (domain, problem) of the timed cases: an 81-step barman and a 108-step termes plan in our data
MEASURE_CASES = (("barman", 10), ("termes", 2))


def _reshape(domain: str, plan: list[PlanStep], variant: str) -> list[PlanStep]:
    """A generated-model-like form of a ground-truth plan: barman's clean_shot without the
    beverage (``swapped``: every other shake with its ingredients in the other order), termes
    without numb arguments and one move for three actions; ``invalid``: a middle step left out."""
    rows: list[list[str]] = []
    flip = False
    for s in plan:
        a, args = s.action, list(s.args)
        if domain == "barman" and a == "clean-shot":
            args = args[:1] + args[2:]
        elif domain == "barman" and a == "shake" and variant == "swapped":
            if flip:
                args[1], args[2] = args[2], args[1]
            flip = not flip
        elif domain == "termes":
            args = [x for x in args if not x.startswith("n")]
            a = "move" if a.startswith("move") else a
        rows.append([a.replace("-", "_"), *args])
    if variant == "invalid":
        del rows[len(rows) // 2]
    return [PlanStep(index=i, action=r[0], args=r[1:]) for i, r in enumerate(rows)]


def measure_steps(data_dir: str | None = None, *, repeat: int = 5, out: Any = None) -> list[dict[str, Any]]:
    """Time the whole judgement (:func:`tapas_mcp.bench.judge.judge_plan`: names, steps, the
    validator in process) of reshaped ground-truth plans; one line per case, then p50/p95."""
    out = out or sys.stdout
    data = Dataset(data_dir or default_data_dir())

    async def validate(d: str, p: str, steps: list[PlanStep]) -> Any:
        return validate_against_pddl(d, p, steps)

    rows: list[dict[str, Any]] = []
    for domain, n in MEASURE_CASES:
        if domain not in data.domain_names() or n not in data.problems(domain):
            continue
        gt = GroundTruth(data.domain_pddl(domain), data.problem_pddl(domain, n), data.validation_domain_pddl(domain))
        parsed = load_pddl(gt.vdomain, gt.problem)
        solved = solve_problem(parsed.problem, timeout_s=120, names=parsed.names)
        if solved.status != "solved":
            print(f"{domain} p{n:02d}: the planner found no ground-truth plan ({solved.status}): skipped", file=out)
            continue
        for variant in ("reshaped", "swapped", "invalid") if domain == "barman" else ("reshaped", "invalid"):
            plan = _reshape(domain, solved.plan, variant)
            times = []
            for _ in range(repeat):
                gt._model = None  # each judgement parses and grounds the ground truth again
                t0 = time.perf_counter()
                got = asyncio.run(judge_plan(plan, gt, validate=validate))
                times.append(time.perf_counter() - t0)
            st = got.get("steps") or {}
            row = {"domain": domain, "problem": n, "variant": variant, "steps": len(plan), "verdict": got["category"],
                   "method": got.get("method"), "nodes": st.get("nodes"), "pruned": st.get("pruned"),
                   "search_s": st.get("seconds"), "median_s": round(statistics.median(times), 4),
                   "max_s": round(max(times), 4), "times": times}
            rows.append(row)
            print(f"{domain:8s} p{n:02d} {variant:9s} {len(plan):4d} steps  {got['category']:12s} "
                  f"method {got.get('method') or '-':6s} nodes {st.get('nodes')!s:>6s} pruned {st.get('pruned')!s:>5s}  "
                  f"search {1000 * (st.get('seconds') or 0):7.1f} ms  judgement median {1000 * row['median_s']:7.1f} ms "
                  f"max {1000 * row['max_s']:7.1f} ms", file=out)
    every = sorted(t for r in rows for t in r["times"])
    if every:
        p95 = every[min(len(every) - 1, int(round(0.95 * (len(every) - 1))))]
        print(f"step correspondence: {len(every)} judgements over {len(rows)} cases; p50 "
              f"{1000 * statistics.median(every):.0f} ms, p95 {1000 * p95:.0f} ms (target <= 2000 ms per judgement)",
              file=out)
    return rows
