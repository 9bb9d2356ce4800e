"""``tapas-mcp bench adapt``: the paper's novel-constraint experiment (its Table III) on our own data.

Four sets of five problems in ``resources/benchmarks/adapt/<set>/`` (written for this project):
blocksworld with a colour goal, blocksworld with a size goal and a stacking constraint, grippers
with a battery goal and a move cost, floortile with a battery goal and move/paint costs. Each
problem gives the agents a natural-language domain, an initial state that *withholds* facts (the
colours, sizes or battery levels), and a task; the withheld facts are what a simulated user
answers when the agents ask. Each problem has a ground-truth PDDL model (numeric where needed).

Per problem the runner drives ``ops.llm.plan_task`` (domain → initial state → goal → solve),
answers the agents' questions (``--answer-mode answers``: the MCP path without elicitation,
needs_input → a second call with ``answers``; ``elicit``: the elicitation callback inside the
call), maps the plan's action and object names onto the ground-truth model and validates it there
(UP's validator, numeric constraints included); plan_task's plan-intent check runs inside (off with
``TAPAS_AGENT_INTENT_CHECK=0``). Each record carries the formulation's ``assumptions``, the
``memories`` applied and declined, ``intent_check`` (verdict, rounds, revisions, violated
requirements, note), ``llm_by_agent``, ``intent_check_cost`` and ``without_check``. It counts **assumed instead of asked**: a withheld
fact that no question asked for although the agents committed an initial state anyway (and
whether the assumed value happened to equal the withheld one).

Why a simulated user matches questions to facts by keywords: question ids and wording are the
LLM's own. A question matches a fact when all of the fact's ``match`` patterns occur in it; a
question that names only the group (``"what colour is each block?"``) gets all facts of the group
as one text answer. Unmatched questions are answered "unknown" and reported.

Options mirror ``bench llmp``: ``--sets``, ``--problems``, ``--repetitions``, ``--model`` (one or
more model names over the ``TAPAS_LLM_*`` configuration), ``--scripted FILE`` (ScriptedBackend
replies per problem: the mechanics, never a capability claim), ``--out`` (records.jsonl,
results.json, report.md; resumable: finished records are kept and skipped).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import anyio
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from tapas_mcp import _data
from tapas_mcp.bench.common import (
    BenchError,
    Progress,
    RecordCache,
    atomic_write_json,
    atomic_write_text,
    by_agent,
    fmt_num,
    formulation_counts,
    formulation_fields,
    intent_fields,
    open_runtime,
    parse_int_list,
    without_check,
)
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.ops import llm as llm_ops, planning_ops
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.planning.mapping.facts import ground_truth_info
from tapas_mcp.planning.mapping.plans import map_plan
from tapas_mcp.planning.pddl.names import NO_NAMES, NameMap
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem
from tapas_mcp.planning.validate import validate_plan
from tapas_mcp.results import PlanStep, ValidationResult
from tapas_mcp.vocab import normalise

__all__ = [
    "DATA_DIR",
    "PAPER_SOURCE",
    "PAPER_TABLE_III",
    "AdaptFact",
    "AdaptProblem",
    "AdaptSet",
    "GTCheck",
    "GroundTruth",
    "SimulatedUser",
    "load_sets",
    "main",
    "probe_fact",
    "render_markdown",
    "run_problem",
    "summarise",
]

DATA_DIR = _data.resources("benchmarks", "adapt")
SET_ORDER = ("bw_colour", "bw_size", "grippers_battery", "floortile_battery")

#: The paper's Table III (success rate, GPT-4o), transcribed from tapas-paper.tex.
PAPER_TABLE_III: dict[str, float] = {"bw_colour": 100.0, "bw_size": 90.0, "grippers_battery": 100.0,
                                     "floortile_battery": 70.0}
PAPER_SOURCE = ('Table III of "Adaptive Domain Modeling with Language Models: A Multi-Agent Approach to Task '
                'Planning" (Babu, Schillinger, Asfour, 2025, arXiv:2506.19592), GPT-4o: '
                "Blocksworld color-based goal 100%, size-based goal and action 90%, Grippers battery level "
                "goal and action 100%, Floortile battery level goal and action 70%")


# ------------------------------------------------------------------------------------ data


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AdaptFact(_M):
    """A fact the initial-state text withholds; the simulated user knows it."""

    id: str
    value: str | int | float
    match: list[str] = Field(description="regexes that must all occur in a question for it to ask this fact")
    group: list[str] = Field(default_factory=list, description="regexes of the fact's group (a question asking all)")
    probe: dict[str, Any] = Field(default_factory=dict,
                                  description="how to find the fact in a generated problem PDDL: "
                                              "{'atom': [tokens]} or {'numeric': regex, 'args': [tokens]}")


class AdaptProblem(_M):
    id: str
    gt_problem: str
    initial_state_nl: str
    task_nl: str
    facts: list[AdaptFact]
    notes: str = ""


class AdaptSet(_M):
    name: str
    title: str
    constraint: str
    paper_success_pct: float
    domain_nl: str
    gt_domain: str
    action_aliases: dict[str, list[str]] = Field(default_factory=dict)
    problems: list[AdaptProblem]
    root: Path | None = Field(default=None, exclude=True)

    def domain_pddl(self) -> str:
        return (self.root / self.gt_domain).read_text(encoding="utf-8")

    def problem_pddl(self, p: AdaptProblem) -> str:
        return (self.root / p.gt_problem).read_text(encoding="utf-8")


def load_sets(root: Path | str = DATA_DIR, names: list[str] | None = None) -> list[AdaptSet]:
    """The sets under ``root`` (all, or ``names`` in that order); bad data -> InvalidInput."""
    root = Path(root)
    available = sorted(p.name for p in root.iterdir() if (p / "set.json").is_file()) if root.is_dir() else []
    wanted = names or [n for n in SET_ORDER if n in available] + [n for n in available if n not in SET_ORDER]
    unknown = [n for n in wanted if n not in available]
    if unknown:
        raise InvalidInput(f"unknown adapt set(s): {', '.join(unknown)}", hint=f"available: {', '.join(available)}")
    out = []
    for n in wanted:
        path = root / n / "set.json"
        try:
            s = AdaptSet.model_validate({**json.loads(path.read_text(encoding="utf-8")), "root": root / n})
        except (ValueError, ValidationError) as exc:
            raise InvalidInput(f"{path}: not a valid adapt set: {str(exc)[:300]}") from None
        for f in [s.gt_domain] + [p.gt_problem for p in s.problems]:
            if not (root / n / f).is_file():
                raise InvalidInput(f"{path}: missing ground-truth file {f}")
        out.append(s)
    return out


# ------------------------------------------------------------------------------------ the user


def _words(text: str) -> str:
    return " " + re.sub(r"[^a-z0-9]+", " ", text.lower()) + " "


class SimulatedUser:
    """Answers the agents' questions from the withheld facts (see the module docstring)."""

    def __init__(self, facts: list[AdaptFact]) -> None:
        self.facts = facts
        self.asked: dict[str, list[str]] = {f.id: [] for f in facts}  # fact id -> question ids
        self.unmatched: list[str] = []
        self.questions: list[dict[str, str]] = []

    def _matches(self, patterns: list[str], text: str) -> bool:
        return bool(patterns) and all(re.search(p, text) for p in patterns)

    def answer(self, questions: list[Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for q in questions:
            qid, qtext, qtype = q.id, q.question, getattr(q, "type", "string")
            self.questions.append({"id": qid, "question": qtext, "type": qtype})
            text = _words(qid + " " + qtext)
            hits = [f for f in self.facts if self._matches(f.match, text)]
            if not hits:
                hits = [f for f in self.facts if self._matches(f.group, text)]
                if len(hits) > 1:  # one question for the whole group: a text answer naming each
                    for f in hits:
                        self.asked[f.id].append(qid)
                    out[qid] = "; ".join(f"{f.id.split('_', 1)[-1]}: {f.value}" for f in hits)
                    continue
            if not hits:
                self.unmatched.append(qid)
                out[qid] = "unknown"
                continue
            f = hits[0]
            self.asked[f.id].append(qid)
            out[qid] = _typed(f.value, qtype)
        return out

    def facts_asked(self) -> dict[str, bool]:
        return {k: bool(v) for k, v in self.asked.items()}


def _typed(value: Any, qtype: str) -> Any:
    try:
        if qtype == "integer":
            return int(value)
        if qtype == "number":
            return float(value)
    except (TypeError, ValueError):
        pass
    if qtype == "boolean":
        return bool(value)
    return value if qtype in ("integer", "number") else str(value)


def probe_fact(problem_pddl: str, fact: AdaptFact) -> bool | None:
    """Does the generated problem PDDL hold ``fact``'s value? None: the fact is not found at all."""
    text = problem_pddl.lower()
    pr = fact.probe
    if "atom" in pr:
        toks = [str(t).lower() for t in pr["atom"]]
        atoms = re.findall(r"\(([^()]*)\)", text)
        subject = [a for a in atoms if toks[0] in a.split()]
        if not subject:
            return None
        return any(all(t in a.split() for t in toks) for a in atoms)
    if "numeric" in pr:
        rx = re.compile(r"\(\s*=\s*\(\s*([^()\s]+)([^()]*)\)\s*(-?\d+(?:\.\d+)?)\s*\)")
        args = [str(a).lower() for a in pr.get("args") or []]
        found = [(float(m.group(3))) for m in rx.finditer(text)
                 if re.search(pr["numeric"], m.group(1)) and all(a in m.group(2).split() for a in args)]
        if not found:
            return None
        return any(abs(v - float(fact.value)) < 1e-9 for v in found)
    return None


# ------------------------------------------------------------------------------------ ground truth


class GTCheck(_M):
    valid: bool
    reason: str | None = None
    category: str = Field(description="valid, invalid_plan or unmappable")
    mapped_plan: list[str] = Field(default_factory=list)
    mapping: dict[str, Any] = Field(default_factory=dict, description="generated -> ground-truth names")
    candidates_tried: int = 0


@dataclass
class GroundTruth:
    """A parsed ground-truth problem; plans are renamed with :mod:`tapas_mcp.planning.mapping` (the
    schema-level renaming ``bench llmp`` uses) after the set's action aliases, then validated."""

    aset: AdaptSet
    problem_spec: AdaptProblem
    up_problem: Any = None
    info: Any = None  # mapping.GroundTruthInfo
    names: NameMap = NO_NAMES  # the reader's map back of up_problem's renamed names

    @classmethod
    def load(cls, aset: AdaptSet, p: AdaptProblem) -> GroundTruth:
        dom, prob = aset.domain_pddl(), aset.problem_pddl(p)
        parsed = load_pddl(dom, prob)
        return cls(aset, p, parsed.problem, ground_truth_info(dom, prob), parsed.names)

    def solve(self, timeout_s: float = 60.0):
        return solve_problem(self.up_problem, "auto", timeout_s, names=self.names)

    def validate(self, steps: list[PlanStep]) -> ValidationResult:
        return validate_plan(self.up_problem, steps, names=self.names)

    def alias(self, action: str) -> str:
        """The ground-truth action a set-level alias names (``release`` -> ``drop``), else ``action``."""
        n = normalise(action)
        for gt_action, aliases in self.aset.action_aliases.items():
            if gt_action in self.info.actions and n in {normalise(a) for a in aliases}:
                return gt_action
        return action

    def check(self, steps: list[PlanStep]) -> GTCheck:
        """Rename a generated plan into this model and validate it (numeric constraints included);
        valid when one of the few candidate renamings is valid (like ``bench llmp``)."""
        renamed = [s.model_copy(update={"action": self.alias(s.action)}) for s in steps]
        candidates = map_plan(renamed, self.info)
        if not candidates[0].ok:
            return GTCheck(valid=False, reason=candidates[0].reason, category="unmappable",
                           mapping=candidates[0].describe())
        first = None
        for i, cand in enumerate(candidates, 1):
            res = self.validate(cand.steps)
            if first is None or res.valid:
                first = (cand, res, i)
            if res.valid:
                break
        cand, res, i = first
        return GTCheck(valid=bool(res.valid), reason=None if res.valid else res.reason,
                       category="valid" if res.valid else "invalid_plan", mapped_plan=[s.text() for s in cand.steps],
                       mapping=cand.describe(), candidates_tried=i)


# ------------------------------------------------------------------------------------ the runner


def _q(obj: Any) -> list[Any]:
    return list(getattr(obj, "questions", None) or [])


async def run_problem(rt, services, aset: AdaptSet, p: AdaptProblem, *, answer_mode: str = "answers",
                      max_rounds: int = 4, gt: GroundTruth | None = None, workspace: str | None = None,
                      record_timeout_s: float | None = None) -> dict[str, Any]:
    """One problem through plan_task with the simulated user; a JSON-able record. ``workspace``:
    an existing empty workspace to use (the scripted backend keys its replies by workspace);
    ``record_timeout_s``: wall-clock budget for the whole problem (category ``timeout``)."""
    gt = gt or GroundTruth.load(aset, p)
    user = SimulatedUser(p.facts)
    started = time.perf_counter()
    rec: dict[str, Any] = {"set": aset.name, "problem": p.id, "answer_mode": answer_mode}
    calls = tokens = 0
    rounds = 0
    res = None
    ws = None
    adaptations: list[dict[str, str]] = []
    stages: list[dict[str, Any]] = []
    usages: list[dict[str, Any]] = []
    check_cost = {"calls": 0, "tokens": 0}  # the plan-intent check's share (plan_task measures it)

    def _keep(r) -> None:
        adaptations.extend({"tool": a.tool, "requester": a.requester, "decision": a.decision} for a in r.adaptations)
        stages.extend(o.model_dump(mode="json", exclude={"diff"}) for o in r.stages)
        usages.append(r.llm_usage.model_dump(mode="json"))
        if r.intent_usage is not None:
            check_cost["calls"] += r.intent_usage.calls
            check_cost["tokens"] += r.intent_usage.total_tokens

    async def elicit(message: str, questions: list[Any]) -> dict[str, Any]:
        return user.answer(questions)

    async def drive() -> None:
        nonlocal res, ws, calls, tokens, rounds
        res = await llm_ops.plan_task(rt, aset.domain_nl, p.initial_state_nl, p.task_nl, workspace=workspace,
                                      services=services, elicit=elicit if answer_mode == "elicit" else None)
        ws = res.workspace
        calls, tokens = res.llm_usage.calls, res.llm_usage.total_tokens
        _keep(res)
        while res.status == "needs_input" and rounds < max_rounds:
            rounds += 1
            answers = user.answer(_q(res))
            res = await llm_ops.plan_task(rt, None, None, None, workspace=ws, answers=answers, services=services)
            calls += res.llm_usage.calls
            tokens += res.llm_usage.total_tokens
            _keep(res)

    ws = workspace
    try:
        with anyio.fail_after(record_timeout_s):
            await drive()
    except TimeoutError:
        rec.update(category="timeout", reason=f"no result within {record_timeout_s:g} s")
        res = None
    except TapasError as exc:
        rec.update(category="llm_error" if exc.code.startswith("llm") else "formulation_error",
                   reason=f"{exc.code}: {exc.message}"[:500])
        ws = ws or (exc.details or {}).get("workspace")
        usage = (exc.details or {}).get("llm_usage") or {}
        calls += int(usage.get("calls") or 0)
        tokens += int(usage.get("total_tokens") or 0)
        usages.append(usage)
        res = None
    except Exception as exc:  # noqa: BLE001 - one broken problem is a record, not the end of the run
        rec.update(category="error", reason=f"{type(exc).__name__}: {exc}"[:500])
        res = None
    agents = by_agent(usages)
    if res is not None and res.intent_check is not None:
        intent = intent_fields(res.intent_check)
        if res.status == "needs_input":
            intent.update(verdict="violated", note="a goal revision still waits for the user's answers")
    else:
        intent = intent_fields(None, "turned off (TAPAS_AGENT_INTENT_CHECK=0)" if not services.options.intent_check
                               else "no plan was found to check")
    rec.update(workspace=ws, rounds=rounds, llm_calls=calls, tokens=tokens, adaptations=adaptations,
               llm_by_agent=agents, intent_check_cost=check_cost,
               without_check=without_check(calls, tokens, agents, check_cost), intent_check=intent,
               **formulation_fields(stages))
    if res is not None and "category" not in rec:
        rec["status"] = res.status
        if res.status == "solved" and res.solve is not None:
            plan = res.solve.plan
            if res.plan_truncated and res.plan_id is not None:
                full = rt.store.latest_plan(ws)
                plan = (list(full.result.plan) if full else []) or plan
            chk = gt.check(plan)
            rec.update(category=chk.category, reason=chk.reason, plan=[s.text() for s in plan],
                       mapped_plan=chk.mapped_plan, planner=res.solve.planner,
                       planner_time_s=res.solve.planner_time_s, plan_length=len(plan))
        elif res.status == "needs_input":
            rec.update(category="needs_input_unresolved", reason=f"still asking after {rounds} answer rounds")
        elif res.status == "invalid":
            bad = next((s for s in reversed(res.stages) if s.status == "invalid"), None)
            rec.update(category="formulation_error",
                       reason=(bad.note or (bad.issues[0].message if bad.issues else "")) if bad else "a stage failed")
        else:
            rec.update(category=res.status, reason=(res.solve.message if res.solve else None))
    # assumed instead of asked
    asked = user.facts_asked()
    versions = rt.store.current_versions(ws) if ws else {}
    problem_pddl = None
    if "initial_state" in versions:
        try:
            _, _, problem_pddl, _ = await planning_ops.model_pddl(rt, ws)
        except TapasError:
            problem_pddl = None
    not_asked = [f for f in p.facts if not asked[f.id]]
    assumed = bool(not_asked) and "initial_state" in versions
    rec.update(
        success=rec.get("category") == "valid",
        questions=user.questions, unmatched_questions=user.unmatched, facts_asked=asked,
        assumed=assumed, assumed_facts=[f.id for f in not_asked] if assumed else [],
        assumed_value_matches=({f.id: probe_fact(problem_pddl, f) for f in not_asked} if assumed and problem_pddl
                               else {}),
        wall_s=round(time.perf_counter() - started, 3),
    )
    return rec


# ------------------------------------------------------------------------------------ reports


def summarise(records: list[dict[str, Any]], sets: list[AdaptSet]) -> list[dict[str, Any]]:
    rows = []
    by_label: dict[str, list[dict]] = {}
    for r in records:
        by_label.setdefault(r.get("config", "default"), []).append(r)
    for label, recs in by_label.items():
        for s in sets:
            mine = [r for r in recs if r["set"] == s.name]
            if not mine:
                continue
            n = len(mine)
            ok = sum(r["success"] for r in mine)
            cats: dict[str, int] = {}
            for r in mine:
                cats[r.get("category") or "?"] = cats.get(r.get("category") or "?", 0) + 1
            rows.append({
                "config": label, "set": s.name, "domain": s.title, "constraint": s.constraint, "runs": n,
                "success": ok, "success_pct": round(100.0 * ok / n, 1), "paper_pct": PAPER_TABLE_III.get(s.name),
                "asked_all": sum(all(r["facts_asked"].values()) for r in mine),
                "assumed": sum(r["assumed"] for r in mine),
                "assumed_lucky": sum(1 for r in mine if r["assumed"] and r["assumed_value_matches"]
                                     and all(v for v in r["assumed_value_matches"].values())),
                "success_without_assuming": sum(1 for r in mine if r["success"] and not r["assumed"]),
                "categories": cats, "llm_calls": sum(r["llm_calls"] for r in mine),
                "tokens": sum(r["tokens"] for r in mine), "wall_s": round(sum(r["wall_s"] for r in mine), 1),
                **formulation_counts(mine),
            })
    return rows


def render_markdown(rows: list[dict[str, Any]], meta: Mapping[str, Any]) -> str:
    lines = ["# bench adapt: adaptability to novel goal constraints (paper Table III)", ""]
    if meta.get("scripted"):
        lines += ["**Scripted backend: these figures test the benchmark's mechanics, not a model.**", ""]
    lines += [(f"Configuration(s): {', '.join(meta.get('configs') or ['default'])}; answer mode "
              f"{meta.get('answer_mode')}; repetitions {meta.get('repetitions')}; {meta.get('date', '')}"), "",
              ("| Config | Domain | New constraint type | Paper (GPT-4o) | Ours | runs | asked all facts | "
              "assumed instead of asked | succeeded without assuming | failures |"),
              "|---|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        fails = ", ".join(f"{k} {v}" for k, v in sorted(r["categories"].items()) if k != "valid") or "-"
        paper = f"{r['paper_pct']:.0f}%" if r["paper_pct"] is not None else "-"
        lines.append(f"| {r['config']} | {r['domain']} | {r['constraint']} | {paper} | {r['success_pct']:.0f}% "
                     f"({r['success']}/{r['runs']}) | {r['runs']} | {r['asked_all']} | {r['assumed']} | "
                     f"{r['success_without_assuming']} | {fails} |")
    lines += ["", "Formulations, the plan-intent check and cost per problem (medians over the runs):", "",
              ("| Config | Domain | runs | with assumptions | intent satisfied / revised / violated / not_run | "
               "memories applied / declined | LLM calls | tokens | LLM calls without the check | tokens without "
               "the check |"),
              "|---|---|---:|---:|:---:|:---:|---:|---:|---:|---:|"]
    for r in rows:
        v = r.get("intent") or {}
        lines.append(f"| {r['config']} | {r['domain']} | {r['runs']} | {r.get('with_assumptions', 0)} | "
                     f"{v.get('satisfied', 0)} / {v.get('revised', 0)} / {v.get('violated', 0)} / {v.get('not_run', 0)} "
                     f"| {r.get('memories_applied', 0)} / {r.get('memories_declined', 0)} | "
                     f"{fmt_num(r.get('median_llm_calls'))} | {fmt_num(r.get('median_tokens'))} | "
                     f"{fmt_num(r.get('median_llm_calls_without_check'))} | {fmt_num(r.get('median_tokens_without_check'))} |")
    lines += ["", ("Without the check: the calls and tokens minus the plan-intent check's own calls (the "
                   "`intent_checker` and the goal revisions it caused, as plan_task measures them). "
                   "Not_run: the check was off (`TAPAS_AGENT_INTENT_CHECK=0`), no plan was found, or the checker "
                   "failed (the records' `intent_check.note` says which).")]
    if meta.get("scripted"):
        lines.append("Scripted: the calls count the mechanics; the tokens are the scripted backend's estimates, "
                     "not a model's cost.")
    lines += ["", f"Paper figures: {PAPER_SOURCE}.", "",
              ("Success: the plan, mapped onto the ground-truth model (action and object names normalised, "
              "arguments fitted by type), is valid there, numeric constraints included (UP "
              "SequentialPlanValidator). Assumed instead of asked: a withheld fact no question asked for, "
              "while an initial state was committed anyway.")]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ CLI


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tapas-mcp bench adapt", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", help=f"comma-separated sets (default: all: {', '.join(SET_ORDER)})")
    ap.add_argument("--problems", default="1-5", help="problem numbers per set, e.g. 1-5 or 1,3 (default 1-5)")
    ap.add_argument("--repetitions", type=int, default=1)
    ap.add_argument("--model", action="append", default=[], metavar="SPEC",
                    help="a configuration name=...,provider=...,model=...,temperature=... (repeatable; as in "
                         "bench llmp); default: the TAPAS_LLM_* environment")
    ap.add_argument("--temperature", help="comma-separated temperatures (each configuration at each)")
    ap.add_argument("--scripted", metavar="FILE",
                    help='scripted replies: a bench script {"<set>": {"pNN": {"<agent>": [replies]}}, "*": {...}} '
                         "(the mechanics, never a claim about a model)")
    ap.add_argument("--answer-mode", choices=["answers", "elicit"], default="answers",
                    help="answers: needs_input, then a second call with `answers` (clients without elicitation); "
                         "elicit: the elicitation callback inside the call")
    ap.add_argument("--data", default=str(DATA_DIR), help="data directory (default: resources/benchmarks/adapt)")
    ap.add_argument("--home", help="TAPAS home for the runs (default: a fresh temporary directory)")
    ap.add_argument("--out", default=None,
                    help="output directory (records/, results.json, report.md; default: a new folder under the "
                         "system's temporary directory, printed at the end; reuse it with --out to resume)")
    ap.add_argument("--fresh", action="store_true", help="recompute records already in --out")
    ap.add_argument("--record-timeout", type=float, default=1800.0,
                    help="wall-clock budget per problem in seconds (then category timeout; default 1800)")
    ap.add_argument("--check-data", action="store_true",
                    help="no LLM: solve every ground-truth problem with our planners and validate the plans")
    return ap


def _select(sets: list[AdaptSet], numbers: list[int]) -> list[tuple[AdaptSet, AdaptProblem]]:
    out = []
    for s in sets:
        ids = {f"p{n:02d}" for n in numbers}
        missing = sorted(ids - {p.id for p in s.problems})
        if missing:
            raise BenchError(f"set {s.name} has no problem {', '.join(missing)}",
                             hint=f"it has {', '.join(p.id for p in s.problems)}")
        out += [(s, p) for p in s.problems if p.id in ids]
    return out


def _configs(args):
    # lazy: the harness's helpers load when a bench runs, not for `bench --help`
    from tapas_mcp.bench.common import (
        BenchError,
        ModelConfig,
        ScriptBook,
        expand_configs,
        parse_float_list,
        parse_model_spec,
    )
    temps = parse_float_list(args.temperature, what="temperature") if args.temperature else None
    if args.scripted:
        if args.model or temps:
            raise BenchError("--scripted excludes --model and --temperature")
        return [ModelConfig(name="scripted", scripted=True)], ScriptBook.load(args.scripted)
    if args.model:
        return expand_configs([parse_model_spec(m) for m in args.model], temps), None
    inherited = ModelConfig(name="env").describe()  # the environment's LLM, resolved by the harness (_common)
    if not inherited.get("provider"):
        raise BenchError("no LLM is configured: set TAPAS_LLM_PROVIDER, TAPAS_LLM_MODEL (and TAPAS_LLM_BASE_URL / "
                         "TAPAS_LLM_API_KEY), or pass --model name=...,provider=...,model=...",
                         hint="for a smoke run of the mechanics without any model: --scripted FILE")
    name = inherited.get("model") or inherited.get("provider") or "env"
    return expand_configs([ModelConfig(name=name)], temps), None


def check_data(sets: list[AdaptSet], out=None) -> int:
    """Every ground-truth problem solvable by our planners and its plan valid: the data is consistent."""
    out = out or sys.stdout
    bad = 0
    for s in sets:
        for p in s.problems:
            gt = GroundTruth.load(s, p)
            r = gt.solve()
            chk = gt.check(r.plan) if r.status == "solved" else None
            ok = bool(chk and chk.valid)
            bad += not ok
            print(f"{s.name:18s} {p.id}  {r.status:10s} {r.planner or '-':14s} {len(r.plan):3d} steps  "
                  f"{'valid' if ok else 'INVALID: ' + str(chk.reason if chk else r.message)}", file=out)
    n = sum(len(s.problems) for s in sets)
    print(f"{n - bad} of {n} ground-truth problems solved and validated", file=out)
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        try:
            sets = load_sets(args.data, [x.strip() for x in args.sets.split(",") if x.strip()] if args.sets else None)
        except InvalidInput as exc:
            raise BenchError(exc.message, hint=exc.hint) from None
        if args.check_data:
            return check_data(sets)
        chosen = _select(sets, parse_int_list(args.problems, lo=1, hi=99, what="problem"))
        if args.repetitions < 1:
            raise BenchError("--repetitions must be >= 1")
        if args.record_timeout <= 0:
            raise BenchError("--record-timeout must be > 0")
        configs, book = _configs(args)
        return asyncio.run(_run(args, sets, chosen, configs, book))
    except BenchError as exc:
        return exc.report("tapas-mcp bench adapt")


def _scripted_services(book, paths: dict[str, tuple[str, ...]]):
    """LLMServices whose every agent answers from the bench script at the workspace's task path."""
    def answer(request):
        meta = request.metadata or {}
        ws = str(meta.get("workspace") or "")
        return book.reply(paths.get(ws, ()), str(meta.get("agent") or "?"), instance=ws)

    backend = ScriptedBackend(answer, model="scripted")
    return LLMServices(lambda agent: backend, env={})


async def _run(args, sets, chosen, configs, book) -> int:
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tapas-bench-adapt-"))
    cache = RecordCache(out / "records")
    describe = {c.name: c.describe() for c in configs}
    for c in configs:
        if not c.scripted:
            LLMServices(env=c.env()).require()
    jobs = [(c, s, p, rep) for c in configs for rep in range(1, args.repetitions + 1) for s, p in chosen]
    progress = Progress(len(jobs), label="adapt ")
    paths: dict[str, tuple[str, ...]] = {}
    services: dict[str, Any] = {}
    records = []
    tmp = None if args.home else tempfile.TemporaryDirectory(prefix="tapas-adapt-")
    try:
        with open_runtime(args.home or tmp.name) as rt:
            for c, s, p, rep in jobs:
                key = (c.name, s.name, p.id, f"rep{rep}")
                old = None if args.fresh else cache.get(*key)
                if old is not None:
                    records.append(old)
                    progress.update(f"{c.name} {s.name}/{p.id} rep {rep}: {old.get('category')}", cached=True)
                    continue
                if c.name not in services:
                    services[c.name] = (_scripted_services(book, paths) if c.scripted
                                        else LLMServices(None, env=c.env()))
                info, _ = rt.store.ensure(None)
                paths[info.id] = (s.name, p.id)
                rec = await run_problem(rt, services[c.name], s, p, answer_mode=args.answer_mode, workspace=info.id,
                                        record_timeout_s=args.record_timeout)
                rec.update(config=c.name, config_describe=describe[c.name], scripted=c.scripted, rep=rep,
                           finished_at=time.time())
                cache.put(rec, *key)
                records.append(rec)
                progress.update(f"{c.name} {s.name}/{p.id} rep {rep}: {rec['category']}"
                                + (f" (assumed {','.join(rec['assumed_facts'])})" if rec["assumed"] else "")
                                + f" {rec['wall_s']:.1f}s")
    finally:
        if tmp is not None:
            tmp.cleanup()
    rows = summarise(records, sets)
    meta = {"configs": [c.name for c in configs], "describe": describe, "answer_mode": args.answer_mode,
            "repetitions": args.repetitions, "scripted": any(c.scripted for c in configs),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "paper_source": PAPER_SOURCE}
    atomic_write_json(out / "results.json", {"meta": meta, "summary": rows, "records": records})
    md = render_markdown(rows, meta)
    atomic_write_text(out / "report.md", md)
    print(md)
    print(f"tapas-mcp bench adapt: records, results.json and report.md under {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
