"""The run: stage 1 (each domain) and stage 2 (each problem) per configuration and repetition,
records cached as they finish (:func:`run_llmp`)."""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path
from typing import Any

from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.bench.common import (
    BenchError,
    ModelConfig,
    Progress,
    RecordCache,
    atomic_write_text,
    intent_fields,
    open_runtime,
)
from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.bench.llmp.dataset import Dataset, check_domains, default_data_dir, pid, split_problem_text
from tapas_mcp.bench.llmp.judging import Judge
from tapas_mcp.bench.llmp.records import MAX_RECORDED_STEPS, SCHEMA, LLMPOptions, Run, classify_error
from tapas_mcp.bench.llmp.script import Tasks, scripted_factory
from tapas_mcp.bench.llmp.user import MAX_USER_ROUNDS, BenchUser
from tapas_mcp.bench.report import write_reports
from tapas_mcp.errors import Conflict, TapasError
from tapas_mcp.llm import make_backend
from tapas_mcp.config import load_llm_config
from tapas_mcp.ops import debug_ops, domain_ops, planning_ops
from tapas_mcp.ops.authoring import submit_stage
from tapas_mcp.ops.llm import check_plan_intent, generate_stage
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.ops.state import StoredState, update_state

__all__ = ["run_llmp"]


class _Runner:
    def __init__(self, rt: Any, opts: LLMPOptions, data: Dataset) -> None:
        self.rt = rt
        self.opts = opts
        self.data = data
        self.cache = RecordCache(opts.out / "records")
        self.tasks = Tasks()
        self.services: dict[str, Any] = {}
        self.judge = Judge(rt, data)
        self._gt_code: dict[str, str] = {}
        self._sem = asyncio.Semaphore(max(1, opts.workers))
        self.fingerprints: dict[str, str] = {}
        self.describe: dict[str, dict] = {}
        self.user = BenchUser(opts.user)

    # ---------------------------------------------------------------- setup

    def services_for(self, cfg: ModelConfig) -> Any:
        if cfg.name not in self.services:
            if cfg.scripted:
                factory = scripted_factory(self.opts.script, self.tasks)
                self.services[cfg.name] = LLMServices(factory, options=self.rt.settings.agent, env={})
            else:
                env = cfg.env()
                self.services[cfg.name] = LLMServices(None, env=env)  # the agent options of ``env`` too
        return self.services[cfg.name]

    def close(self) -> None:
        for s in self.services.values():
            s.close()

    def prepare(self) -> None:
        for cfg in self.opts.configs:
            extra = {"gt_domain": self.opts.gt_domain, "probe": self.opts.probe, "user": self.opts.user,
                     "intent_check": self.services_for(cfg).options.intent_check}
            if not (self.opts.gt_domain or self.opts.frozen_domain):  # records of the frozen protocol differ
                extra["shared_domain"] = True
            self.describe[cfg.name] = cfg.describe()
            self.fingerprints[cfg.name] = cfg.fingerprint(extra=extra)
            if not cfg.scripted:
                try:  # fail before the first record on a wrong configuration (missing model, key ...)
                    backend = make_backend(load_llm_config(cfg.env()), agent="domain_generator")
                    close = getattr(backend, "close", None)
                    if close:
                        close()
                except TapasError as exc:
                    raise BenchError(f"configuration {cfg.name!r}: {exc.message}", hint=exc.hint) from None

    def _cached(self, key: tuple[str, ...], cfg: ModelConfig) -> dict | None:
        rec = self.cache.get(*key)
        if rec is None:
            return None
        if rec.get("config_fingerprint") != self.fingerprints[cfg.name]:
            raise BenchError(
                f"{self.cache.path(*key)} was recorded for configuration {cfg.name!r} with other settings "
                f"({rec.get('config_describe')}, gt_domain={rec.get('gt_domain')}, probe={rec.get('probe')})",
                hint="use another --out directory, or another name= for this configuration")
        if rec.get("category") in self.opts.retry:
            return None
        return rec

    def _base(self, cfg: ModelConfig, domain: str, rep: int) -> dict[str, Any]:
        return {"schema": SCHEMA, "config": cfg.name, "config_fingerprint": self.fingerprints[cfg.name],
                "config_describe": self.describe[cfg.name], "scripted": cfg.scripted, "domain": domain,
                "repetition": rep, "gt_domain": self.opts.gt_domain, "probe": self.opts.probe, "user": self.opts.user}

    def _new_workspace(self, path: tuple[str, ...], title: str) -> str:
        info, _ = self.rt.store.ensure(None, title=f"bench llmp: {title}")
        self.tasks.paths[info.id] = path
        return info.id

    # ---------------------------------------------------------------- stage 1

    def stage1_key(self, cfg: ModelConfig, domain: str, rep: int) -> tuple[str, ...]:
        return (cfg.name, domain, f"domain-r{rep}")

    async def stage1(self, cfg: ModelConfig, domain: str, rep: int, progress: Progress) -> dict:
        key = self.stage1_key(cfg, domain, rep)
        cached = self._cached(key, cfg)
        if cached is not None:
            progress.update(f"{cfg.name} {domain} domain r{rep}: {cached['category']}", cached=True)
            return cached
        async with self._sem:
            rec = await self._stage1(cfg, domain, rep)
        self.cache.put(rec, *key)
        if rec.get("domain_code"):
            atomic_write_text(self.cache.path(*key).with_suffix(".py"), rec["domain_code"])
        progress.update(f"{cfg.name} {domain} domain r{rep}: {rec['category']} ({rec['wall_s']:.1f} s)")
        return rec

    async def _stage1(self, cfg: ModelConfig, domain: str, rep: int) -> dict:
        services = self.services_for(cfg)
        run = Run()
        rec = self._base(cfg, domain, rep) | {"kind": "domain", "problem": None}
        t0 = time.perf_counter()
        ws = self._new_workspace((domain,), f"{domain} domain")
        category, reason, code = "ok", None, None
        probe: dict[str, Any] = {"run": self.opts.probe != "none"}
        dialogue: list[dict[str, Any]] = []
        try:
            async with asyncio.timeout(self.opts.record_timeout_s):
                res = await generate_stage(self.rt, "domain", self.data.domain_nl(domain), workspace=ws,
                                           services=services)
                run.add(res)
                if not res.accepted:
                    category, reason = "formulation_error", f"domain {res.status}: " + "; ".join(
                        i.message for i in res.issues[:3])
                elif self.opts.probe != "none" and not self.data.has_example(domain):
                    probe["run"] = False
                    probe["note"] = "the domain has no p_example files"
                elif self.opts.probe != "none":
                    self.tasks.paths[ws] = (domain, "example")
                    init_text, goal_text = split_problem_text(self.data.example_nl(domain))
                    for stage, text in (("initial_state", init_text), ("goal", goal_text)):
                        r = await self._generate(stage, text, ws, services, run, self.data.example_pddl(domain),
                                                 dialogue)
                        probe[stage] = r.status
                        if not r.accepted:
                            break
        except TimeoutError:
            category, reason = "timeout", f"stage 1 took longer than {self.opts.record_timeout_s:g} s"
        except Exception as exc:  # noqa: BLE001 - every failure becomes a record
            run.add_error(exc)
            category, reason = classify_error(exc)
        art = self.rt.store.artifact(ws, "domain")
        if art is not None:  # a domain passed the checks (perhaps changed on a downstream request)
            code = art.text
            if category != "ok":  # the probe failed after that: the domain still counts
                probe["error"] = f"{category}: {reason}"
                category, reason = "ok", None
        rec |= {"user_dialogue": dialogue, "asked_user": bool(dialogue)}
        rec |= {"success": category == "ok", "category": category, "reason": reason, "workspace": ws,
                "domain_version": art.version if art is not None else None, "domain_code": code, "probe_result": probe,
                "wall_s": round(time.perf_counter() - t0, 3), "planner_s": None, "finished_at": time.time()}
        rec |= run.fields()
        return rec

    async def _generate(self, stage: str, text: str, ws: str, services: Any, run: Run, gt_problem: str,
                        dialogue: list[dict[str, Any]]) -> Any:
        """One stage through the agents, the simulated user answering (:meth:`_answered`)."""
        return await self._answered(
            stage, lambda: generate_stage(self.rt, stage, text, workspace=ws, services=services),
            lambda answers: generate_stage(self.rt, stage, None, workspace=ws, answers=answers, services=services),
            text=text, ws=ws, services=services, run=run, gt_problem=gt_problem, dialogue=dialogue)

    async def _answered(self, what: str, first: Any, again: Any, *, text: str, ws: str, services: Any, run: Run,
                        gt_problem: str, dialogue: list[dict[str, Any]], check: bool = False) -> Any:
        """``first()``; while it needs input, the simulated user (``--user``) answers and
        ``again(answers)`` continues, at most :data:`MAX_USER_ROUNDS` times."""
        res = await first()
        run.add(res, check=check)
        rounds = 0
        while res.status == "needs_input" and self.opts.user != "none" and rounds < MAX_USER_ROUNDS:
            rounds += 1
            answers, info = await self.user.answer(res.questions, services=services, workspace=ws,
                                                   gt_problem=gt_problem, task_text=text)
            dialogue.append({"stage": what, "round": rounds, **info})
            res = await again(answers)
            run.add(res, check=check)
        if res.status == "needs_input":  # --user none, or still asking: the questions stay on record
            dialogue.append({"stage": what, "round": rounds + 1, "by": "unanswered", "answers": {},
                             "questions": [{"id": q.id, "question": q.question, "type": q.type} for q in res.questions]})
        return res

    async def _debug(self, ws: str, services: Any, solved: Any, run: Run, out: dict[str, Any]) -> Any:
        """As in plan_task: a model without a plan (unsolvable, or a timeout with its explanation)
        goes to the solver-debugger; its rounds are on record (``debug``) and its LLM calls counted."""
        status = solved.result.status
        solved, failed = await debug_ops.debug_for_agents(self.rt, ws, solved, services=services,
                                                          timeout_s=self.opts.timeout_s)
        if failed is not None:
            out["debug"] = {"after": status, "outcome": "not_run", "error": failed}
        if solved.debug is None:
            return solved
        dbg = solved.debug
        run.usages.append(dbg.llm_usage.model_dump(mode="json"))
        out["debug"] = {"after": status, "outcome": dbg.outcome, "rounds": len(dbg.rounds),
                        "stages": [r.stage for r in dbg.rounds],
                        "failure": dbg.rounds[0].failure[:1000] if dbg.rounds else None}
        return solved

    async def _intent(self, ws: str, services: Any, solved: Any, run: Run, domain: str, n: int,
                      dialogue: list[dict[str, Any]]) -> tuple[Any, dict[str, Any]]:
        """The plan-intent check (as in plan_task) on the solved plan: (the plan after the check,
        the record's ``intent_check``). A revision that asks the user is answered like a stage."""
        if not services.options.intent_check:
            return solved, intent_fields(None, "turned off (TAPAS_AGENT_INTENT_CHECK=0)")
        text = self.data.problem_nl(domain, n)
        res = await self._answered(
            "intent_check",
            lambda: check_plan_intent(self.rt, ws, solved=solved, services=services, timeout_s=self.opts.timeout_s),
            lambda answers: check_plan_intent(self.rt, ws, answers=answers, services=services,
                                              timeout_s=self.opts.timeout_s),
            text=text, ws=ws, services=services, run=run, gt_problem=self.data.problem_pddl(domain, n),
            dialogue=dialogue, check=True)
        info = intent_fields(res.intent_check)
        if res.status == "needs_input":  # the revision stays suspended: the last committed goal's plan is judged
            info.update(verdict="violated", note="a goal revision asked the user and got no answer; the plan of "
                                                 "the last committed goal is judged")
        return res.solved or solved, info

    # ---------------------------------------------------------------- stage 2

    def _gt_domain_code(self, domain: str) -> str:
        if domain not in self._gt_code:
            first = self.data.problems(domain)[0]
            self._gt_code[domain] = ground_truth_code(self.data.domain_pddl(domain),
                                                      self.data.problem_pddl(domain, first), name=domain).domain
        return self._gt_code[domain]

    def stage2_key(self, cfg: ModelConfig, domain: str, n: int, rep: int) -> tuple[str, ...]:
        return (cfg.name, domain, f"{pid(n)}-r{rep}")

    async def stage2(self, cfg: ModelConfig, domain: str, n: int, rep: int, domain_rec: dict | None,
                     progress: Progress) -> dict:
        key = self.stage2_key(cfg, domain, n, rep)
        cached = self._cached(key, cfg)
        if cached is not None:
            progress.update(f"{cfg.name} {domain} {pid(n)} r{rep}: {cached['category']}", cached=True)
            return cached
        async with self._sem:
            rec = await self._stage2(cfg, domain, n, rep, domain_rec)
        self.cache.put(rec, *key)
        progress.update(f"{cfg.name} {domain} {pid(n)} r{rep}: {rec['category']} ({rec['wall_s']:.1f} s)")
        return rec

    def shared_name(self, cfg: ModelConfig, domain: str, domain_rec: dict) -> str:
        """The shared domain of one stage-1 domain record (configuration, domain, repetition)."""
        raw = f"llmp-{cfg.name}-{domain}-r{domain_rec.get('repetition') or 1}".lower()
        return re.sub(r"[^a-z0-9_-]+", "-", raw)[:64]

    def _start_shared(self, cfg: ModelConfig, domain: str, n: int, domain_rec: dict) -> tuple[str, dict[str, Any]]:
        """A problem's workspace on the newest accepted version of its stage-1 domain's shared domain
        (published at the first problem): the fixes earlier problems made reach it. Returns the
        workspace and what the record says: name, version, and which problem's fix made it."""
        name = self.shared_name(cfg, domain, domain_rec)
        origin = domain_rec.get("workspace")
        try:
            self.rt.store.add_domain_version(
                name, "domain", domain_rec["domain_code"], author="domain_generator", reason="the stage-1 domain",
                description=self.data.domain_nl(domain),
                origin_workspace=origin if origin and self.rt.store.exists(origin) else None)
        except Conflict:  # published by an earlier problem (or run)
            pass
        info, _, v = domain_ops.new_workspace(self.rt, name, title=f"bench llmp: {domain} {pid(n)}")
        self.tasks.paths[info.id] = (domain, pid(n))
        made_by = "stage 1"
        if v.version > 1:
            title = (self.rt.store.get(v.origin_workspace).title or "") if v.origin_workspace and \
                self.rt.store.exists(v.origin_workspace) else ""
            made_by = title.rsplit(" ", 1)[-1] if title.startswith("bench llmp:") else "a deleted workspace"
        return info.id, {"name": name, "version": v.version, "made_by": made_by}

    def _shared_outcome(self, ws: str, shared: dict[str, Any]) -> dict[str, Any]:
        """``shared`` plus the versions this problem's domain changes proposed (and their status)."""
        mine = [{"version": v.version, "status": v.status, "reason": v.status_reason[:300]}
                for v in self.rt.store.domain_versions(shared["name"]) if v.origin_workspace == ws]
        return {**shared, "changes": mine}

    async def _stage2(self, cfg: ModelConfig, domain: str, n: int, rep: int, domain_rec: dict | None) -> dict:
        rec = self._base(cfg, domain, rep) | {
            "kind": "problem", "problem": n, "problem_id": pid(n),
            "duplicate_of": self.data.duplicate_of(domain, n),
            "goal_holds_initially": self.data.goal_holds_initially(domain, n),
            "domain_source": "ground_truth" if self.opts.gt_domain else "generated",
        }
        run = Run()
        dialogue: list[dict[str, Any]] = []
        t0 = time.perf_counter()
        out: dict[str, Any] = {"category": "formulation_error", "reason": None, "planner_s": None, "planner": None,
                               "plan_length": None, "solve_status": None, "mapping": None, "validation": None,
                               "mapping_candidates_tried": 0,
                               "intent_check": intent_fields(None, "no plan was found to check"
                                                             if self.services_for(cfg).options.intent_check
                                                             else "turned off (TAPAS_AGENT_INTENT_CHECK=0)")}
        if self.opts.gt_domain:
            code = self._gt_domain_code(domain)
        else:
            code = (domain_rec or {}).get("domain_code")
            rec["domain_record"] = f"{domain}/domain-r{(domain_rec or {}).get('repetition')}" if domain_rec else None
        shared = None
        if code and not (self.opts.gt_domain or self.opts.frozen_domain):
            ws, shared = self._start_shared(cfg, domain, n, domain_rec)
        else:
            ws = self._new_workspace((domain, pid(n)), f"{domain} {pid(n)}")
        rec["workspace"] = ws
        try:
            if not code:  # the problem fails for the stage-1 reason (an LLM outage stays an llm_error)
                cause = (domain_rec or {}).get("category")
                out["category"] = cause if cause in ("llm_error", "timeout") else "formulation_error"
                out["reason"] = ("stage 1 produced no domain for this configuration and repetition"
                                 + (f" ({cause}: {(domain_rec or {}).get('reason')})" if cause else ""))
                raise _Done
            async with asyncio.timeout(self.opts.record_timeout_s):
                sub = None if shared is not None else await submit_stage(
                    self.rt, "domain", code, workspace=ws, author="domain_generator",
                    reason="ground-truth domain (--gt-domain)" if self.opts.gt_domain else "the stage-1 generated domain")
                if sub is not None and not sub.accepted:
                    out["reason"] = "the domain does not build: " + "; ".join(i.message for i in sub.issues[:3])
                    raise _Done
                # the Domain Generator may be asked for changes: it needs its description
                def with_description(st: StoredState) -> None:
                    st.agents = AgentMemory(descriptions={"domain": self.data.domain_nl(domain)})

                update_state(self.rt.store, ws, with_description)  # under the state's version, retried
                init_text, goal_text = split_problem_text(self.data.problem_nl(domain, n))
                for stage, text in (("initial_state", init_text), ("goal", goal_text)):
                    res = await self._generate(stage, text, ws, self.services_for(cfg), run,
                                               self.data.problem_pddl(domain, n), dialogue)
                    if res.status == "needs_input":
                        out["reason"] = (f"the {stage} generator asked the user "
                                         f"({', '.join(q.id for q in res.questions)}); "
                                         + ("the benchmark gives no answers (--user none)" if self.opts.user == "none"
                                            else f"still asking after {MAX_USER_ROUNDS} answered rounds"))
                        raise _Done
                    if not res.accepted:
                        out["reason"] = f"{stage} {res.status}: " + "; ".join(i.message for i in res.issues[:3])
                        raise _Done
                solved = await planning_ops.solve(self.rt, workspace=ws, timeout_s=self.opts.timeout_s)
                solved = await self._debug(ws, self.services_for(cfg), solved, run, out)
                if self.services_for(cfg).options.intent_check:  # until it finishes (an error ends the record)
                    out["intent_check"] = intent_fields(None, "the check did not finish: see category and reason")
                solved, out["intent_check"] = await self._intent(ws, self.services_for(cfg), solved, run, domain, n,
                                                                 dialogue)
                r = solved.result
                out.update(solve_status=r.status, planner=r.planner, planner_s=r.planner_time_s or r.total_time_s,
                           plan_length=r.length if r.status == "solved" else None)
                if r.status == "solved":
                    await self._check(domain, n, r.plan, out, ws)
                elif r.status == "unsolvable":
                    out.update(category="unsolvable", unsolvable_proven=r.proven,
                               reason=r.message or ("the planner proved the model unsolvable" if r.proven else
                                                    "the planner gave up without a plan (not a proof)"))
                elif r.status == "timeout":
                    out.update(category="timeout", reason=r.message or f"no plan within {self.opts.timeout_s:g} s")
                else:
                    out.update(category="formulation_error",
                               reason=f"solve {r.status}: {r.message or (r.error.message if r.error else '')}"[:500])
        except _Done:
            pass
        except TimeoutError:
            out.update(category="timeout", reason=f"the record took longer than {self.opts.record_timeout_s:g} s")
        except Exception as exc:  # noqa: BLE001 - every failure becomes a record
            run.add_error(exc)
            cat, why = classify_error(exc)
            out.update(category=cat, reason=why)
        rec |= out
        rec |= {"user_dialogue": dialogue, "asked_user": bool(dialogue)}
        rec["shared_domain"] = self._shared_outcome(ws, shared) if shared is not None else None
        if out["category"] != "ok" and "failure" not in out:
            rec["failure"] = {"category": out["category"], "detail": out.get("reason")}
        rec |= {"success": out["category"] == "ok", "wall_s": round(time.perf_counter() - t0, 3),
                "finished_at": time.time()}
        rec |= run.fields()
        return rec

    async def _check(self, domain: str, n: int, plan: list, out: dict[str, Any], ws: str) -> None:
        """Judge the plan against the ground truth (:mod:`tapas_mcp.bench.judge`: names, then the
        generated problem's facts for objects no name matches, then step correspondence)."""
        out["plan"] = [{"action": s.action, "args": list(s.args)} for s in plan][:MAX_RECORDED_STEPS]
        out.update(await self.judge.judge(domain, n, plan, ws))


class _Done(Exception):
    """Stop a record early (its category and reason are already set)."""


async def run_llmp(opts: LLMPOptions) -> tuple[list[dict], dict[str, Path]]:
    """Run the benchmark; returns (records, report paths)."""
    data = Dataset(opts.data or default_data_dir())
    opts.domains = check_domains(data, opts.domains)
    numbers: dict[str, list[int]] = {}
    for d in opts.domains:
        numbers[d] = list(opts.problems) if opts.problems else data.problems(d)
        missing = [n for n in numbers[d] if n not in data.problems(d)]
        if missing:
            raise BenchError(f"{d} has no problem(s) {', '.join(map(str, missing))}",
                             hint=f"it has {', '.join(map(str, data.problems(d)))}")
    opts.out.mkdir(parents=True, exist_ok=True)
    stage1 = opts.stage in ("1", "both") and not opts.gt_domain
    stage2 = opts.stage in ("2", "both")
    reps = range(1, opts.repetitions + 1)
    total = (len(opts.configs) * len(opts.domains) * len(reps) if stage1 else 0) + (
        len(opts.configs) * sum(len(v) for v in numbers.values()) * len(reps) if stage2 else 0)
    progress = Progress(total, label="llmp ", enabled=not opts.quiet)
    records: list[dict] = []
    # the paper ran without procedural memory (context memory cleared between runs): no agent
    # retrieves memories during the benchmark
    # stage 2 shares each stage-1 domain between its problems (a fix flows to the later ones, checked)
    # unless --frozen-domain (or --gt-domain) keeps every problem on its own copy
    shared = not (opts.frozen_domain or opts.gt_domain)
    with open_runtime(opts.out / "home", memory_agents="none", domain_updates="auto" if shared else "off") as rt:
        runner = _Runner(rt, opts, data)
        try:
            runner.prepare()
            domain_recs: dict[tuple[str, str, int], dict] = {}
            if stage1:
                jobs = [(c, d, r) for c in opts.configs for d in opts.domains for r in reps]
                got = await asyncio.gather(*(runner.stage1(c, d, r, progress) for c, d, r in jobs))
                for (c, d, r), rec in zip(jobs, got):
                    domain_recs[(c.name, d, r)] = rec
                records += got
            if stage2:
                if not opts.gt_domain and not stage1:
                    for c in opts.configs:
                        for d in opts.domains:
                            for r in reps:
                                rec = runner.cache.get(*runner.stage1_key(c, d, r))
                                if rec is not None:
                                    domain_recs[(c.name, d, r)] = rec
                    lacking = sorted({f"{c.name}/{d}" for c in opts.configs for d in opts.domains
                                      if not any((c.name, d, r) in domain_recs for r in reps)})
                    if lacking:
                        raise BenchError(f"--stage 2 needs the stage-1 domains, and {opts.out} has none for "
                                         + ", ".join(lacking[:5]),
                                         hint="run --stage 1 (or --stage both) first with the same --out, "
                                              "or pass --gt-domain")

                def domain_for(c: ModelConfig, d: str, r: int) -> dict | None:
                    # the same repetition's domain; else the first repetition that has one
                    rec = domain_recs.get((c.name, d, r))
                    if rec and rec.get("domain_code"):
                        return rec
                    return next((domain_recs[(c.name, d, q)] for q in reps
                                 if domain_recs.get((c.name, d, q), {}).get("domain_code")), rec)

                jobs2 = [(c, d, n, r) for c in opts.configs for d in opts.domains for r in reps for n in numbers[d]]
                records += await asyncio.gather(*(runner.stage2(c, d, n, r, None if opts.gt_domain
                                                                else domain_for(c, d, r), progress)
                                                  for c, d, n, r in jobs2))
        finally:
            runner.close()
    paths: dict[str, Path] = {}
    if opts.report:
        paths = write_reports(RecordCache(opts.out / "records").all(), opts.out)
    return records, paths
