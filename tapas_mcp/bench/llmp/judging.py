"""The judge's fields of a record (:class:`Judge`: ground truths parsed once per problem) and
``--rejudge``: the records of an earlier run judged again with today's judge."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from tapas_mcp.bench.common import BenchError, RecordCache, atomic_write_json, open_runtime
from tapas_mcp.bench.judge import GroundTruth, judge_plan
from tapas_mcp.bench.llmp.dataset import Dataset, pid
from tapas_mcp.bench.llmp.records import MAX_RECORDED_STEPS, PROG
from tapas_mcp.bench.report import write_reports
from tapas_mcp.errors import TapasError
from tapas_mcp.ops import planning_ops
from tapas_mcp.planning import api
from tapas_mcp.results import PlanStep

__all__ = ["JUDGE_FIELDS", "Judge", "rejudge"]


class Judge:
    """The judge's record fields for a plan of this run (ground truths parsed once per problem)."""

    def __init__(self, rt: Any, data: Dataset) -> None:
        self.rt = rt
        self.data = data
        self._gt_info: dict[tuple[str, str, int], Any] = {}

    def _gt(self, domain: str, which: str, n: int) -> Any:
        key = (domain, which, n)
        if key not in self._gt_info:
            self._gt_info[key] = GroundTruth(self.data.domain_pddl(domain), self.data.problem_pddl(domain, n),
                                             self.data.validation_domain_pddl(domain))
        return self._gt_info[key]

    async def judge(self, domain: str, n: int, plan: list, ws: str | None) -> dict[str, Any]:
        """The judge's record fields for ``plan`` of workspace ``ws`` (its model: the facts)."""
        async def validate(d: str, p: str, steps: list) -> Any:
            return await api.validate_pddl(self.rt.pool, self.rt.settings, d, p, steps)

        async def generated() -> tuple[str, str]:
            _, gen_domain, gen_problem, _ = await planning_ops.model_pddl(self.rt, ws)
            return gen_domain, gen_problem

        return await judge_plan(plan, self._gt(domain, "domain", n), validate=validate,
                                generated_pddl=generated if ws else None)


#: the fields the judge writes into a record (replaced as a whole when a record is re-judged)
JUDGE_FIELDS = ("category", "reason", "method", "mapping", "mapped_plan", "validation", "mapping_candidates_tried",
                 "failure", "steps")


async def rejudge(out: Path, data: Dataset, *, quiet: bool = False) -> tuple[dict[str, int], dict[str, Path]]:
    """Re-judge the problem records under ``out/records`` with today's judge (no LLM call, no
    planner run) and rewrite the report. Returns (counts, report paths); a record whose plan
    cannot be found is left as it was (counted ``kept``)."""
    root = out / "records"
    if not root.is_dir():
        raise BenchError(f"{out} has no records/ folder: nothing to re-judge",
                         hint="pass the --out directory of an earlier bench llmp run")
    counts = {"rejudged": 0, "changed": 0, "kept": 0}
    with open_runtime(out / "home", memory_agents="none") as rt:
        judge = Judge(rt, data)
        for path in sorted(root.rglob("*.json")):
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if not isinstance(rec, dict) or rec.get("kind") != "problem" or rec.get("solve_status") != "solved":
                continue
            domain, n, ws = rec.get("domain"), rec.get("problem"), rec.get("workspace")
            where = f"{rec.get('config')} {domain} {pid(n) if isinstance(n, int) else n} r{rec.get('repetition')}"
            if domain not in data.domain_names() or n not in data.problems(domain):
                counts["kept"] += 1
                if not quiet:
                    print(f"{PROG} --rejudge: {where}: not in {data.root}: kept", file=sys.stderr)
                continue
            raw = rec.get("plan")
            if raw is None and ws:
                try:  # a record written before the plan was kept: the run's workspace has it
                    found = rt.store.latest_plan(ws)
                    raw = ([s.model_dump() for s in found.result.plan] if found is not None else None)
                except TapasError:
                    raw = None
            if not isinstance(raw, list):
                counts["kept"] += 1
                if not quiet:
                    print(f"{PROG} --rejudge: {where}: no plan in the record or under {out / 'home'}: kept",
                          file=sys.stderr)
                continue
            plan = [PlanStep(index=i, action=str(s["action"]), args=[str(a) for a in s.get("args") or []])
                    for i, s in enumerate(raw)]
            has_ws = bool(ws)
            if has_ws:
                try:
                    rt.store.get(ws)
                except TapasError:
                    has_ws = False
            try:
                got = await judge.judge(domain, n, plan, ws if has_ws else None)
            except TapasError as exc:
                counts["kept"] += 1
                if not quiet:
                    print(f"{PROG} --rejudge: {where}: not judged ({exc.code}: {exc.message}): kept", file=sys.stderr)
                continue
            before = rec.get("category")
            for k in JUDGE_FIELDS:
                rec.pop(k, None)
            rec |= got
            rec["plan"] = [{"action": s.action, "args": list(s.args)} for s in plan][:MAX_RECORDED_STEPS]
            if rec["category"] != "ok" and "failure" not in rec:
                rec["failure"] = {"category": rec["category"], "detail": rec.get("reason")}
            rec["success"] = rec["category"] == "ok"
            rec["rejudged"] = {"from": before, "at": time.time()}
            atomic_write_json(path, rec)
            counts["rejudged"] += 1
            counts["changed"] += before != rec["category"]
            if not quiet:
                print(f"{PROG} --rejudge: {where}: {before} -> {rec['category']}"
                      + (f" ({rec['method']})" if rec.get("method") else ""), file=sys.stderr)
    paths = write_reports(RecordCache(root).all(), out)
    return counts, paths
