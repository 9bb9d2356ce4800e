"""``tapas-mcp bench llmp``: the paper's protocol (its Table I) on the LLM+P domains, or on any
folder of domains in the LLM+P layout (:class:`Dataset`; domain names are the folder names).

Stage 1 (per configuration, domain, repetition): the Domain Generator writes the domain from
``domain.nl`` (critic loop as in the product). Downstream feedback is allowed: unless
``--probe none``, the Initial State and Goal Generators then formulate the domain's *in-context
example* problem (``p_example.nl``, not one of the test problems) and may ask the Domain
Generator for changes (``missing_or_incorrect_fluent``, ``action_modification``); the domain
version after that is the stage-1 domain.

Stage 2 (per configuration, domain, problem, repetition): a fresh workspace gets the stage-1
domain (or, with ``--gt-domain``, the ground-truth domain written as UP code), the agents
formulate the initial state (from the whole ``pNN.nl``) and the goal (from its "Your goal is ..."
part); when they ask the user, the simulated user (:class:`BenchUser`, ``--user``) answers and the
stage resumes. The model is solved (``ops.planning_ops.solve``) and, as in ``plan_task``, the
plan-intent check runs (``ops.llm.check_plan_intent``: a violated requirement of the text goes
back to the Goal Generator and the task is solved again; off with ``TAPAS_AGENT_INTENT_CHECK=0``;
a revision's questions are answered by the simulated user too). The plan after the check (the
revised one when revised) is judged (:mod:`tapas_mcp.bench.judge`): renamed into the ground-truth
vocabulary (:mod:`tapas_mcp.planning.mapping`: by name, else by the generated problem's facts) or,
when its actions have another shape, matched step by step (:mod:`tapas_mcp.planning.mapping.steps`), and
validated against the ground-truth domain and problem (tyreworld: against
``domain_validation.pddl``, as LLM+P gave VAL, and, recorded beside it, against the stricter
``domain.pddl``). Success = a valid plan there. ``--rejudge --out DIR`` judges the records of an
earlier run again (no LLM call) and rewrites the report.

Each problem record also carries ``assumptions`` (every generation's), ``memories`` (applied and
declined, with the reason), ``intent_check`` (verdict, rounds, revisions, violated requirements,
note; ``not_run`` with the reason when it did not run), ``llm_by_agent``, ``intent_check_cost``
(the LLM calls and tokens of the check's own calls: the checker and the goal revisions it caused)
and ``without_check`` (the record's calls and tokens minus that cost).

Every record is a JSON file under ``--out/records/<config>/<domain>/`` written atomically when it
is complete, so an interrupted run (Ctrl-C) resumes where it stopped; at the end the report
(:mod:`tapas_mcp.bench.report`) is written: ``table.md``, ``records.json``, ``chart.png``.

Data anomalies are computed, not listed (:meth:`Dataset.duplicate_of`,
:meth:`Dataset.goal_holds_initially`): duplicated problems (storage p12 = p01, tyreworld p09 = p02
in our copy) are run and counted (the paper counts 20) but flagged ``duplicate_of``; problems whose
goal holds initially (blocksworld p01, grippers p01/p20) have the empty plan as a valid plan.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_mcp.bench._common import (
    BenchError,
    ModelConfig,
    Progress,
    RecordCache,
    ScriptBook,
    atomic_write_text,
    by_agent,
    expand_configs,
    formulation_fields,
    intent_fields,
    open_runtime,
    parse_float_list,
    parse_int_list,
    parse_model_spec,
    usage_totals,
    without_check,
)

__all__ = [
    "CATEGORIES",
    "DATA_HELP",
    "DOMAINS",
    "SCHEMA",
    "UPSTREAM_COMMIT",
    "UPSTREAM_REPO",
    "Dataset",
    "BenchUser",
    "LLMPOptions",
    "USER_MODES",
    "build_parser",
    "default_data_dir",
    "ground_truth_script",
    "main",
    "rejudge",
    "run_llmp",
    "split_problem_text",
]

PROG = "tapas-mcp bench llmp"
SCHEMA = "tapas-bench-llmp/1"
#: the paper's seven domains (Table I), in its order: used to order reports, never to restrict --domains
DOMAINS = ("barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld")
CATEGORIES = ("ok", "formulation_error", "unsolvable", "invalid_plan", "unmappable", "budget", "timeout", "llm_error")
#: generated plan steps kept in a record (for --rejudge)
MAX_RECORDED_STEPS = 5000
#: where the seven domains come from (LLM+P, Liu et al. 2023, arXiv:2304.11477)
UPSTREAM_REPO = "https://github.com/Cranial-XIX/llm-pddl"
UPSTREAM_COMMIT = "f5f897ccabfb19d5158e5a7ac4cb36517cd4c2e0"
DATA_HELP = (f"the LLM+P benchmark data (LLM+P by Liu et al., 2023) comes from {UPSTREAM_REPO} "
             f"(commit {UPSTREAM_COMMIT}, its domains/ folder): clone it and pass "
             "--data <clone>/domains (or set TAPAS_LLMP_DATA); any folder of domains in that layout works "
             "(<d>/domain.nl, domain.pddl, pNN.nl, pNN.pddl, p_example.nl, p_example.pddl), as does the "
             "layout with problems/ and example/ sub-folders")

_GOAL_SPLIT = re.compile(r"^\s*(your|the) goal is", re.IGNORECASE | re.MULTILINE)
_PROBLEM_FILE = re.compile(r"^p(\d+)\.pddl$")


def default_data_dir() -> Path:
    """``$TAPAS_LLMP_DATA``, else ``../shared/benchmarks/llmp`` beside the checkout.

    An installed wheel has no checkout (and does not ship the LLM+P data): there is no default then,
    and the error says to pass ``--data`` (not a path made up from the install folder)."""
    env = os.environ.get("TAPAS_LLMP_DATA")
    if env:
        return Path(env).expanduser()
    from tapas_mcp import _data

    checkout = _data.checkout_root()
    if checkout is None:
        raise BenchError("no LLM+P benchmark data: this is an installed package, not a checkout, so there is "
                         "no default folder; pass --data DIR or set TAPAS_LLMP_DATA", hint=DATA_HELP)
    return (checkout.parent / "shared" / "benchmarks" / "llmp").resolve()


def split_problem_text(text: str) -> tuple[str, str]:
    """(initial-state text, goal text) of a ``pNN.nl``: the goal starts at "Your goal is".

    The initial-state generator gets the whole text (objects named only in the goal stay
    visible); the goal generator gets the goal part. Without the marker both get everything.
    """
    m = _GOAL_SPLIT.search(text)
    if not m:
        return text.strip(), text.strip()
    return text.strip(), text[m.start():].strip()


class Dataset:
    """The domains of one data folder in either LLM+P layout; domain names are the folder names.

    * upstream (``Cranial-XIX/llm-pddl``, ``domains/``): ``<d>/{domain.nl, domain.pddl, pNN.nl,
      pNN.pddl, p_example.nl, p_example.pddl}``;
    * our shared copy: ``<d>/{domain.nl, domain.pddl}``, ``<d>/problems/pNN.*``,
      ``<d>/example/p_example.*`` (and tyreworld's ``domain_validation.pddl``).

    A folder counts as a domain when it holds ``domain.nl``, ``domain.pddl`` and at least one
    ``pNN.pddl``. Duplicated problems and problems whose goal holds initially are computed from
    the files (:meth:`duplicate_of`, :meth:`goal_holds_initially`), not listed.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self._cache: dict[Path, str] = {}
        self._dups: dict[str, dict[int, int]] = {}
        found = []
        if self.root.is_dir():
            for d in sorted(p for p in self.root.iterdir() if p.is_dir()):
                if (d / "domain.nl").is_file() and (d / "domain.pddl").is_file() and self._problem_files(d.name):
                    found.append(d.name)
        if not found:
            why = "does not exist" if not self.root.exists() else "holds no domain folder"
            raise BenchError(f"no LLM+P benchmark data: {self.root} {why}", hint=DATA_HELP)
        self._domains = found

    def domain_names(self) -> list[str]:
        """The domains found (the paper's seven first, in its order, then the others by name)."""
        return sorted(self._domains, key=lambda d: (DOMAINS.index(d) if d in DOMAINS else len(DOMAINS), d))

    def _dir(self, d: str) -> Path:
        if d not in self._domains:
            raise BenchError(f"unknown domain {d!r} in {self.root}", hint="domains: " + ", ".join(self.domain_names()))
        return self.root / d

    def _problem_files(self, d: str) -> dict[int, Path]:
        base = self.root / d
        folder = base / "problems" if (base / "problems").is_dir() else base
        out = {}
        for p in folder.glob("p*.pddl"):
            m = _PROBLEM_FILE.match(p.name)
            if m:
                out[int(m.group(1))] = p
        return out

    def _read(self, path: Path) -> str:
        if path not in self._cache:
            try:
                self._cache[path] = path.read_text(encoding="utf-8")
            except OSError as exc:
                raise BenchError(f"cannot read benchmark file {path}: {exc}") from None
        return self._cache[path]

    def _example(self, d: str, suffix: str) -> Path:
        base = self._dir(d)
        sub = base / "example" / f"p_example.{suffix}"
        return sub if sub.is_file() else base / f"p_example.{suffix}"

    def domain_nl(self, d: str) -> str:
        return self._read(self._dir(d) / "domain.nl")

    def domain_pddl(self, d: str) -> str:
        return self._read(self._dir(d) / "domain.pddl")

    def validation_domain_pddl(self, d: str) -> str | None:
        p = self._dir(d) / "domain_validation.pddl"
        return self._read(p) if p.is_file() else None

    def problem_pddl(self, d: str, n: int) -> str:
        path = self._problem_files(self._dir(d).name).get(n)
        if path is None:
            raise BenchError(f"{d} has no problem p{n:02d}")
        return self._read(path)

    def problem_nl(self, d: str, n: int) -> str:
        return self._read(self._problem_files(self._dir(d).name)[n].with_suffix(".nl"))

    def has_example(self, d: str) -> bool:
        return self._example(d, "nl").is_file()

    def example_nl(self, d: str) -> str:
        return self._read(self._example(d, "nl"))

    def example_pddl(self, d: str) -> str:
        return self._read(self._example(d, "pddl"))

    def problems(self, d: str) -> list[int]:
        return sorted(self._problem_files(self._dir(d).name))

    def duplicate_of(self, d: str, n: int) -> int | None:
        """The lowest-numbered earlier problem with the same PDDL (the problem name aside) and NL."""
        if d not in self._dups:
            seen: dict[tuple[str, str], int] = {}
            dups: dict[int, int] = {}
            for k in self.problems(d):
                pddl = re.sub(r"\(\s*problem\s+[^\s()]+\s*\)", "(problem)", self.problem_pddl(d, k).lower())
                nl_path = self._problem_files(d)[k].with_suffix(".nl")
                nl = self._read(nl_path) if nl_path.is_file() else ""
                key = (" ".join(pddl.split()), " ".join(nl.split()))
                if key in seen:
                    dups[k] = seen[key]
                else:
                    seen[key] = k
            self._dups[d] = dups
        return self._dups[d].get(n)

    def goal_holds_initially(self, d: str, n: int) -> bool:
        """True when every goal atom is true initially and the goal is a plain conjunction of atoms."""
        from tapas_mcp.planning.mapping.facts import facts_from_pddl

        text = self.problem_pddl(d, n)
        facts = facts_from_pddl(self.domain_pddl(d), text)
        goal_part = text.lower().split("(:goal", 1)[-1]
        if re.search(r"\((not|or|imply|exists|forall|[<>]=?|=)\s", goal_part.split("(:metric")[0]):
            return False
        init = {tuple(a) for a in facts.init}
        return all(tuple(a) in init for a in facts.goal)


@dataclass
class LLMPOptions:
    domains: list[str] | None = None  # None: every domain of the data folder
    problems: list[int] | None = None  # None: every problem of each domain
    stage: str = "both"
    repetitions: int = 2
    configs: list[ModelConfig] = field(default_factory=list)
    workers: int = 1
    timeout_s: float = 60.0
    record_timeout_s: float = 1800.0
    out: Path = Path("bench-llmp")
    data: Path | None = None
    gt_domain: bool = False
    #: stage 2 on each stage-1 domain as generated (the paper's protocol), not on its shared domain
    frozen_domain: bool = False
    probe: str = "example"
    user: str = "defaults"
    script: ScriptBook | None = None
    retry: tuple[str, ...] = ()
    report: bool = True
    quiet: bool = False


def _pid(n: int) -> str:
    return f"p{n:02d}"


# ------------------------------------------------------------------------------------ scripted LLM


class _Tasks:
    """workspace id -> task path (``(domain,)`` or ``(domain, "pNN")``) for the scripted backend."""

    def __init__(self) -> None:
        self.paths: dict[str, tuple[str, ...]] = {}


def _scripted_factory(book: ScriptBook, tasks: _Tasks):
    from tapas_mcp.llm import ScriptedBackend

    def answer(request):
        meta = request.metadata or {}
        ws = str(meta.get("workspace") or "")
        return book.reply(tasks.paths.get(ws, ()), str(meta.get("agent") or "?"), instance=ws)

    backend = ScriptedBackend(answer, model="scripted")
    return lambda agent: backend


def ground_truth_script(data: Dataset, domains: list[str], problems: list[int] | None, *, probe: bool = True) -> dict:
    """A bench script whose replies are the ground truth written as UP code (for smoke tests:
    it exercises the mechanics end to end; it says nothing about any model). A domain whose example
    PDDL does not parse gets no probe replies (its probe then fails; the domain still counts)."""
    from tapas_mcp.bench.gt_code import ground_truth_code
    from tapas_mcp.errors import PDDLError

    def py(code: str) -> str:
        return f"Here is the code.\n```python\n{code}```\n"

    script: dict[str, Any] = {"*": {"critic": '{"score": 1.0, "feedback": "scripted: accepted"}',
                                    "intent_checker": '{"score": 1.0, "violated": [], "feedback": "scripted: no '
                                                      'requirement checked"}'}}
    for d in domains:
        numbers = problems or data.problems(d)
        first = data.problem_pddl(d, numbers[0])
        entry: dict[str, Any] = {"domain_generator": py(ground_truth_code(data.domain_pddl(d), first, name=d).domain)}
        if probe and data.has_example(d):
            try:
                ex = ground_truth_code(data.domain_pddl(d), data.example_pddl(d), name=d)
            except PDDLError:  # floortile's example PDDL uses robot2 and black without declaring them
                ex = None
            if ex is not None:
                entry["example"] = {"initial_state_generator": py(ex.initial_state), "goal_generator": py(ex.goal)}
        for n in numbers:
            c = ground_truth_code(data.domain_pddl(d), data.problem_pddl(d, n), name=d)
            entry[_pid(n)] = {"initial_state_generator": py(c.initial_state), "goal_generator": py(c.goal)}
        script[d] = entry
    return script


# ------------------------------------------------------------------------------------ the simulated user

USER_MODES = ("defaults", "oracle", "none")
#: answer rounds per stage before the record ends (an agent that keeps asking)
MAX_USER_ROUNDS = 3
_PDDL_ATOM = re.compile(r"\(\s*:?[\w-]+(?:\s+[^()\s]+)*\s*\)")


class BenchUser:
    """Answers the agents' questions (``needs_input``) so the record continues.

    ``defaults``: every question gets :func:`default_answer` ("not stated in the task; use the
    natural default ..."). ``oracle``: an LLM user-simulator (the configuration's backend, agent
    ``user_simulator``, prompt ``resources/prompts/user_simulator.md``) that sees the ground-truth
    problem PDDL and the task text and answers only the questions asked, in words; an answer that
    still contains PDDL atoms is rewritten to words (``(on a b)`` -> ``on a b``) and flagged.
    ``none``: no answers (the record ends as ``formulation_error``).
    """

    def __init__(self, mode: str) -> None:
        if mode not in USER_MODES:
            raise BenchError(f"--user must be one of {', '.join(USER_MODES)}")
        self.mode = mode

    async def answer(self, questions: list[Any], *, services: Any, workspace: str, gt_problem: str,
                     task_text: str) -> tuple[dict[str, Any], dict[str, Any]]:
        """(answers by question id, what to record about this round)."""
        asked = [{"id": q.id, "question": q.question, "type": q.type} for q in questions]
        if self.mode == "defaults":
            text = default_answer()
            return {q.id: text for q in questions}, {"questions": asked, "answers": {q.id: text for q in questions},
                                                      "by": "defaults"}
        from tapas_mcp.agents.prompts import system_prompt
        from tapas_mcp.llm.types import LLMRequest, Message

        prompt = (f"The task text the assistant was given:\n{task_text.strip()}\n\n"
                  f"The true problem (ground-truth PDDL, for you only):\n{gt_problem.strip()}\n\n"
                  "The assistant's questions (JSON):\n" + json.dumps(asked, indent=1))
        req = LLMRequest(messages=[Message.system(system_prompt("user_simulator")), Message.user(prompt)],
                         response_format="json", metadata={"agent": "user_simulator", "workspace": workspace})
        backend = services.backend("user_simulator")
        reply = await asyncio.to_thread(backend.complete, req)
        got = _json_object(reply.text)
        answers: dict[str, Any] = {}
        notes = []
        for q in questions:
            if q.id not in got:
                answers[q.id] = default_answer()
                notes.append(f"{q.id}: not answered by the simulator (default given)")
                continue
            value = got[q.id]
            if isinstance(value, str) and _PDDL_ATOM.search(value):
                value = _PDDL_ATOM.sub(lambda m: m.group(0).strip("() ").replace(":", ""), value)
                notes.append(f"{q.id}: PDDL in the answer rewritten to words")
            answers[q.id] = value if isinstance(value, (str, int, float, bool)) else json.dumps(value)
        info = {"questions": asked, "answers": answers, "by": "oracle",
                "llm_tokens": reply.usage.total_tokens}
        if notes:
            info["notes"] = notes
        return answers, info


def default_answer() -> str:
    """The ``--user defaults`` answer (``resources/prompts/user_defaults.md``)."""
    from tapas_mcp.agents.prompts import system_prompt

    return system_prompt("user_defaults").strip()


def _json_object(text: str) -> dict[str, Any]:
    """The first JSON object in a reply (``{}`` when there is none)."""
    start = text.find("{")
    while start != -1:
        try:
            obj, _ = json.JSONDecoder().raw_decode(text[start:])
            if isinstance(obj, dict):
                return obj
        except ValueError:
            pass
        start = text.find("{", start + 1)
    return {}


# ------------------------------------------------------------------------------------ the runner


def _adaptation_counts(adaptations: list[dict]) -> dict[str, int]:
    out = {"applied": 0, "rejected": 0, "failed": 0, "refused_recursion_limit": 0}
    for a in adaptations:
        out[a.get("decision", "failed")] = out.get(a.get("decision", "failed"), 0) + 1
    return out


def _critic_iterations(stages: list[dict]) -> int:
    return sum(int(s.get("iterations") or 0) for s in stages)


class _Run:
    """Accumulates what one record's LLM-mode calls did (usage, stages, adaptations); the usage of
    the plan-intent check's calls also on its own (``check=True``)."""

    def __init__(self) -> None:
        self.usages: list[dict] = []
        self.check_usages: list[dict] = []
        self.stages: list[dict] = []
        self.adaptations: list[dict] = []
        self.notes: list[str] = []

    def add(self, result: Any, *, check: bool = False) -> None:
        self.usages.append(result.llm_usage.model_dump(mode="json"))
        if check:
            self.check_usages.append(self.usages[-1])
        self.stages += [s.model_dump(mode="json", exclude={"diff"}) for s in result.stages]
        self.adaptations += [a.model_dump(mode="json", exclude={"diff"}) for a in result.adaptations]
        self.notes += list(result.notes)

    def add_error(self, exc: BaseException) -> None:
        u = (getattr(exc, "details", None) or {}).get("llm_usage")
        if isinstance(u, dict):
            self.usages.append(u)

    def fields(self) -> dict[str, Any]:
        usage = usage_totals(self.usages)
        agents = by_agent(self.usages)
        check = usage_totals(self.check_usages)
        check_cost = {"calls": check["calls"], "tokens": check["total_tokens"]}
        return {
            "llm_calls": usage["calls"],
            "tokens": usage["total_tokens"],
            "llm_usage": usage,
            "llm_by_agent": agents,
            "intent_check_cost": check_cost,
            "without_check": without_check(usage["calls"], usage["total_tokens"], agents, check_cost),
            **formulation_fields(self.stages),
            "critic_iterations": _critic_iterations(self.stages),
            "fix_rounds": sum(int(s.get("fix_rounds") or 0) for s in self.stages),
            "upstream_requests": _adaptation_counts(self.adaptations),
            "adaptations": [{k: a.get(k) for k in ("tool", "requester", "decision", "reason", "arguments")}
                            for a in self.adaptations][:20],
            "stages": [{k: s.get(k) for k in ("stage", "agent", "status", "version", "iterations", "critic_scores",
                                              "fix_rounds", "note")} for s in self.stages][:30],
            "agent_notes": self.notes[:20],
        }


def _classify_error(exc: BaseException) -> tuple[str, str]:
    from tapas_mcp.errors import TapasError
    from tapas_mcp.llm.exceptions import LLMError

    if isinstance(exc, LLMError):
        return "llm_error", f"{exc.code}: {exc.message}"
    if isinstance(exc, TapasError):
        return "formulation_error", f"{exc.code}: {exc.message}"
    return "formulation_error", f"{type(exc).__name__}: {exc}"[:500]


class _Judge:
    """The judge's record fields for a plan of this run (ground truths parsed once per problem)."""

    def __init__(self, rt: Any, data: Dataset) -> None:
        self.rt = rt
        self.data = data
        self._gt_info: dict[tuple[str, str, int], Any] = {}

    def _gt(self, domain: str, which: str, n: int) -> Any:
        key = (domain, which, n)
        if key not in self._gt_info:
            from tapas_mcp.bench.judge import GroundTruth

            self._gt_info[key] = GroundTruth(self.data.domain_pddl(domain), self.data.problem_pddl(domain, n),
                                             self.data.validation_domain_pddl(domain))
        return self._gt_info[key]

    async def judge(self, domain: str, n: int, plan: list, ws: str | None) -> dict[str, Any]:
        """The judge's record fields for ``plan`` of workspace ``ws`` (its model: the facts)."""
        from tapas_mcp.bench.judge import judge_plan
        from tapas_mcp.ops import planning_ops
        from tapas_mcp.planning import api

        async def validate(d: str, p: str, steps: list) -> Any:
            return await api.validate_pddl(self.rt.pool, self.rt.settings, d, p, steps)

        async def generated() -> tuple[str, str]:
            _, gen_domain, gen_problem, _ = await planning_ops.model_pddl(self.rt, ws)
            return gen_domain, gen_problem

        return await judge_plan(plan, self._gt(domain, "domain", n), validate=validate,
                                generated_pddl=generated if ws else None)


class _Runner:
    def __init__(self, rt: Any, opts: LLMPOptions, data: Dataset) -> None:
        self.rt = rt
        self.opts = opts
        self.data = data
        self.cache = RecordCache(opts.out / "records")
        self.tasks = _Tasks()
        self.services: dict[str, Any] = {}
        self.judge = _Judge(rt, data)
        self._gt_code: dict[str, str] = {}
        self._sem = asyncio.Semaphore(max(1, opts.workers))
        self.fingerprints: dict[str, str] = {}
        self.describe: dict[str, dict] = {}
        self.user = BenchUser(opts.user)

    # ---------------------------------------------------------------- setup

    def services_for(self, cfg: ModelConfig) -> Any:
        from tapas_mcp.ops.runtime import LLMServices

        if cfg.name not in self.services:
            if cfg.scripted:
                factory = _scripted_factory(self.opts.script, self.tasks)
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
                from tapas_mcp.errors import TapasError
                from tapas_mcp.llm import make_backend
                from tapas_mcp.config import load_llm_config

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
        from tapas_mcp.ops.llm import generate_stage

        services = self.services_for(cfg)
        run = _Run()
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
            category, reason = _classify_error(exc)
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

    async def _generate(self, stage: str, text: str, ws: str, services: Any, run: _Run, gt_problem: str,
                        dialogue: list[dict[str, Any]]) -> Any:
        """One stage through the agents, the simulated user answering (:meth:`_answered`)."""
        from tapas_mcp.ops.llm import generate_stage

        return await self._answered(
            stage, lambda: generate_stage(self.rt, stage, text, workspace=ws, services=services),
            lambda answers: generate_stage(self.rt, stage, None, workspace=ws, answers=answers, services=services),
            text=text, ws=ws, services=services, run=run, gt_problem=gt_problem, dialogue=dialogue)

    async def _answered(self, what: str, first: Any, again: Any, *, text: str, ws: str, services: Any, run: _Run,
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

    async def _debug(self, ws: str, services: Any, solved: Any, run: _Run, out: dict[str, Any]) -> Any:
        """As in plan_task: a model without a plan (unsolvable, or a timeout with its explanation)
        goes to the solver-debugger; its rounds are on record (``debug``) and its LLM calls counted."""
        from tapas_mcp.ops import debug_ops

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

    async def _intent(self, ws: str, services: Any, solved: Any, run: _Run, domain: str, n: int,
                      dialogue: list[dict[str, Any]]) -> tuple[Any, dict[str, Any]]:
        """The plan-intent check (as in plan_task) on the solved plan: (the plan after the check,
        the record's ``intent_check``). A revision that asks the user is answered like a stage."""
        from tapas_mcp.ops.llm import check_plan_intent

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
            from tapas_mcp.bench.gt_code import ground_truth_code

            first = self.data.problems(domain)[0]
            self._gt_code[domain] = ground_truth_code(self.data.domain_pddl(domain),
                                                      self.data.problem_pddl(domain, first), name=domain).domain
        return self._gt_code[domain]

    def stage2_key(self, cfg: ModelConfig, domain: str, n: int, rep: int) -> tuple[str, ...]:
        return (cfg.name, domain, f"{_pid(n)}-r{rep}")

    async def stage2(self, cfg: ModelConfig, domain: str, n: int, rep: int, domain_rec: dict | None,
                     progress: Progress) -> dict:
        key = self.stage2_key(cfg, domain, n, rep)
        cached = self._cached(key, cfg)
        if cached is not None:
            progress.update(f"{cfg.name} {domain} {_pid(n)} r{rep}: {cached['category']}", cached=True)
            return cached
        async with self._sem:
            rec = await self._stage2(cfg, domain, n, rep, domain_rec)
        self.cache.put(rec, *key)
        progress.update(f"{cfg.name} {domain} {_pid(n)} r{rep}: {rec['category']} ({rec['wall_s']:.1f} s)")
        return rec

    def shared_name(self, cfg: ModelConfig, domain: str, domain_rec: dict) -> str:
        """The shared domain of one stage-1 domain record (configuration, domain, repetition)."""
        raw = f"llmp-{cfg.name}-{domain}-r{domain_rec.get('repetition') or 1}".lower()
        return re.sub(r"[^a-z0-9_-]+", "-", raw)[:64]

    def _start_shared(self, cfg: ModelConfig, domain: str, n: int, domain_rec: dict) -> tuple[str, dict[str, Any]]:
        """A problem's workspace on the newest accepted version of its stage-1 domain's shared domain
        (published at the first problem): the fixes earlier problems made reach it. Returns the
        workspace and what the record says: name, version, and which problem's fix made it."""
        from tapas_mcp.errors import Conflict
        from tapas_mcp.ops import domain_ops

        name = self.shared_name(cfg, domain, domain_rec)
        origin = domain_rec.get("workspace")
        try:
            self.rt.store.add_domain_version(
                name, "domain", domain_rec["domain_code"], author="domain_generator", reason="the stage-1 domain",
                description=self.data.domain_nl(domain),
                origin_workspace=origin if origin and self.rt.store.exists(origin) else None)
        except Conflict:  # published by an earlier problem (or run)
            pass
        info, _, v = domain_ops.new_workspace(self.rt, name, title=f"bench llmp: {domain} {_pid(n)}")
        self.tasks.paths[info.id] = (domain, _pid(n))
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
        from tapas_mcp.agents.session import STATE_KEY, AgentMemory
        from tapas_mcp.ops import planning_ops
        from tapas_mcp.ops.authoring import submit_stage

        rec = self._base(cfg, domain, rep) | {
            "kind": "problem", "problem": n, "problem_id": _pid(n),
            "duplicate_of": self.data.duplicate_of(domain, n),
            "goal_holds_initially": self.data.goal_holds_initially(domain, n),
            "domain_source": "ground_truth" if self.opts.gt_domain else "generated",
        }
        run = _Run()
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
            ws = self._new_workspace((domain, _pid(n)), f"{domain} {_pid(n)}")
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
                mem = AgentMemory(descriptions={"domain": self.data.domain_nl(domain)})
                state = dict(self.rt.store.get_state(ws).state)
                state[STATE_KEY] = mem.model_dump(mode="json")
                self.rt.store.set_state(ws, state)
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
                    out.update(category="unsolvable", reason=r.message or "the planner proved the model unsolvable")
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
            cat, why = _classify_error(exc)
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
        from tapas_mcp.bench.report import write_reports

        paths = write_reports(RecordCache(opts.out / "records").all(), opts.out)
    return records, paths


#: the fields the judge writes into a record (replaced as a whole when a record is re-judged)
_JUDGE_FIELDS = ("category", "reason", "method", "mapping", "mapped_plan", "validation", "mapping_candidates_tried",
                 "failure", "steps")


async def rejudge(out: Path, data: Dataset, *, quiet: bool = False) -> tuple[dict[str, int], dict[str, Path]]:
    """Re-judge the problem records under ``out/records`` with today's judge (no LLM call, no
    planner run) and rewrite the report. Returns (counts, report paths); a record whose plan
    cannot be found is left as it was (counted ``kept``)."""
    from tapas_mcp.bench._common import atomic_write_json
    from tapas_mcp.bench.report import write_reports
    from tapas_mcp.errors import TapasError
    from tapas_mcp.results import PlanStep

    root = out / "records"
    if not root.is_dir():
        raise BenchError(f"{out} has no records/ folder: nothing to re-judge",
                         hint="pass the --out directory of an earlier bench llmp run")
    counts = {"rejudged": 0, "changed": 0, "kept": 0}
    with open_runtime(out / "home", memory_agents="none") as rt:
        judge = _Judge(rt, data)
        for path in sorted(root.rglob("*.json")):
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if not isinstance(rec, dict) or rec.get("kind") != "problem" or rec.get("solve_status") != "solved":
                continue
            domain, n, ws = rec.get("domain"), rec.get("problem"), rec.get("workspace")
            where = f"{rec.get('config')} {domain} {_pid(n) if isinstance(n, int) else n} r{rec.get('repetition')}"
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
            for k in _JUDGE_FIELDS:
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


# ------------------------------------------------------------------------------------ command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="The TAPAS paper's LLM+P protocol (Table I): stage 1 generates each domain from its NL "
                    "description, stage 2 formulates, solves and validates each problem against the ground "
                    "truth. Records are cached under --out (reruns resume); the report (table.md, records.json, "
                    "chart.png) is written at the end.",
        epilog="Configure the LLM with TAPAS_LLM_* (see README) or --model. Example: "
               "tapas-mcp bench llmp --model name=gpt4o,provider=openai,model=gpt-4o --domains blocksworld "
               "--problems 1-5 --repetitions 1 --out runs/gpt4o",
    )
    p.add_argument("--domains", default=None,
                   help="comma-separated domain folder names (default: every domain of the data folder)")
    p.add_argument("--problems", default=None, help="problem numbers, e.g. 1-5,7 (default: all of each domain)")
    p.add_argument("--stage", choices=("1", "2", "both"), default="both",
                   help="1: domain generation only; 2: problems with the cached stage-1 domains (or --gt-domain); "
                        "both (default)")
    p.add_argument("--repetitions", type=int, default=2, help="repetitions (default 2, as in the paper)")
    p.add_argument("--temperature", default=None,
                   help="temperature(s), comma-separated, e.g. 0,0.1,0.3: every configuration runs at each")
    p.add_argument("--model", action="append", default=[], metavar="SPEC",
                   help="a configuration, repeatable: name=...,provider=openai|azure|anthropic,model=...,"
                        "temperature=...,base_url=...,api_version=...,deployment=...,api_key_env=VAR "
                        "(default: one configuration from the TAPAS_LLM_* environment)")
    p.add_argument("--workers", type=int, default=1, help="records run concurrently (default 1)")
    p.add_argument("--timeout", type=float, default=60.0, help="planner time limit per problem, s (default 60)")
    p.add_argument("--record-timeout", type=float, default=1800.0,
                   help="wall-clock limit per record (LLM calls included), s (default 1800)")
    p.add_argument("--out", default=None,
                   help="output directory: records cache and report (default: a new folder under the system's "
                        "temporary directory, printed at the end; reuse it with --out to resume)")
    p.add_argument("--data", default=None,
                   help="a folder of domains in the LLM+P layout, e.g. a clone of "
                        f"{UPSTREAM_REPO}'s domains/ (default $TAPAS_LLMP_DATA or ../shared/benchmarks/llmp)")
    p.add_argument("--gt-domain", action="store_true",
                   help="stage 2 with the ground-truth domain written as UP code instead of a generated one")
    p.add_argument("--frozen-domain", action="store_true",
                   help="stage 2 runs every problem on its own copy of the stage-1 domain (the paper's protocol); "
                        "default: on the newest accepted version of that domain's shared domain, which the "
                        "earlier problems' checked fixes update (README: Shared domains)")
    p.add_argument("--probe", choices=("example", "none"), default="example",
                   help="stage 1 downstream feedback: formulate the domain's in-context example problem so the "
                        "initial-state and goal generators can request domain changes (default), or none")
    p.add_argument("--user", choices=USER_MODES, default="defaults",
                   help="who answers the agents' questions: defaults (every question: 'not stated in the task; use "
                        "the natural default ...'), oracle (an LLM user-simulator of the configuration that sees the "
                        "ground-truth problem and answers only what was asked, in words), none (no answers: the "
                        "record ends). Default: defaults")
    p.add_argument("--scripted", default=None, metavar="FILE",
                   help="scripted LLM replies from a JSON bench script (smoke tests: mechanics, not a claim)")
    p.add_argument("--write-gt-script", default=None, metavar="FILE",
                   help="write a bench script whose replies are the ground truth as UP code for the chosen "
                        "domains/problems, then exit (for --scripted smoke runs)")
    p.add_argument("--retry", default="", help="categories to recompute instead of reusing the cache, e.g. "
                                               "llm_error,timeout")
    p.add_argument("--rejudge", action="store_true",
                   help="re-judge the records of an earlier run (--out) with today's judge: no LLM calls, no "
                        "planner runs; the report is rewritten")
    p.add_argument("--no-report", action="store_true", help="skip the report at the end")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def check_domains(data: Dataset, domains: list[str] | None) -> list[str]:
    """``domains`` (default: all of ``data``), refused when one is not a domain folder there."""
    if domains is None:
        return data.domain_names()
    bad = [d for d in domains if d not in data.domain_names()]
    if bad or not domains:
        raise BenchError(f"unknown domain(s): {', '.join(bad) or '(none given)'} (not a domain folder of {data.root})",
                         hint="domains: " + ", ".join(data.domain_names()))
    return domains


def _domain_list(text: str | None) -> list[str] | None:
    return None if text is None else [d.strip() for d in text.split(",") if d.strip()]


def _options(args: argparse.Namespace) -> LLMPOptions:
    data = Dataset(args.data or default_data_dir())
    domains = check_domains(data, _domain_list(args.domains))
    if args.repetitions < 1:
        raise BenchError("--repetitions must be >= 1")
    if args.workers < 1:
        raise BenchError("--workers must be >= 1")
    if not 0 < args.timeout <= 3600:
        raise BenchError("--timeout must be in (0, 3600] seconds")
    if args.record_timeout <= 0:
        raise BenchError("--record-timeout must be > 0")
    retry = tuple(c.strip() for c in args.retry.split(",") if c.strip())
    if any(c not in CATEGORIES for c in retry):
        raise BenchError(f"--retry: unknown category in {args.retry!r}", hint="categories: " + ", ".join(CATEGORIES))
    if args.gt_domain and args.stage == "1":
        raise BenchError("--gt-domain replaces stage 1: use it with --stage 2 or both")
    temps = parse_float_list(args.temperature, what="temperature") if args.temperature else None
    problems = parse_int_list(args.problems, lo=0, hi=999, what="problem") if args.problems else None
    script = None
    if args.scripted:
        if args.model:
            raise BenchError("--scripted and --model exclude each other")
        script = ScriptBook.load(args.scripted)
        configs = [ModelConfig(name="scripted", scripted=True)]
        if temps:
            raise BenchError("--temperature has no meaning with --scripted")
    elif args.model:
        configs = expand_configs([parse_model_spec(s) for s in args.model], temps)
    else:
        from tapas_mcp.config import llm_configured as configured

        if not configured():
            raise BenchError(
                "no LLM is configured, so there is nothing to evaluate. Configure one with TAPAS_LLM_PROVIDER "
                "(openai | azure | anthropic), TAPAS_LLM_MODEL, TAPAS_LLM_BASE_URL (e.g. http://127.0.0.1:11434/v1 "
                "for a local Ollama) and TAPAS_LLM_API_KEY (Azure also TAPAS_LLM_API_VERSION), or an [llm] section "
                "in the config file, or pass --model name=...,provider=...,model=... (repeatable)",
                hint="for a smoke run of the mechanics without any model: --scripted FILE "
                     "(make one with --write-gt-script FILE)")
        name = os.environ.get("TAPAS_LLM_MODEL") or os.environ.get("TAPAS_LLM_PROVIDER") or "env"
        configs = expand_configs([ModelConfig(name=name)], temps)
    return LLMPOptions(
        domains=domains, problems=problems, stage=args.stage,
        repetitions=args.repetitions, configs=configs, workers=args.workers, timeout_s=args.timeout,
        record_timeout_s=args.record_timeout, out=_out_dir(args.out), data=data.root,
        gt_domain=args.gt_domain, frozen_domain=args.frozen_domain, probe=args.probe, user=args.user, script=script,
        retry=retry, report=not args.no_report, quiet=args.quiet,
    )


def _out_dir(out: str | None) -> Path:
    """``--out``, or a new folder under the temporary directory (never the current folder)."""
    if out:
        return Path(out)
    import tempfile

    return Path(tempfile.mkdtemp(prefix="tapas-bench-llmp-"))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.write_gt_script:
            data = Dataset(args.data or default_data_dir())
            domains = check_domains(data, _domain_list(args.domains))
            numbers = parse_int_list(args.problems, lo=0, hi=999, what="problem") if args.problems else None
            script = ground_truth_script(data, domains, numbers, probe=args.probe != "none")
            atomic_write_text(args.write_gt_script, json.dumps(script, indent=1) + "\n")
            print(f"wrote {args.write_gt_script}", file=sys.stderr)
            return 0
        if args.rejudge:
            if not args.out:
                raise BenchError("--rejudge needs --out: the directory of the run to re-judge")
            counts, paths = asyncio.run(rejudge(Path(args.out), Dataset(args.data or default_data_dir()),
                                                quiet=args.quiet))
            print(f"{PROG} --rejudge: {counts['rejudged']} records re-judged ({counts['changed']} changed, "
                  f"{counts['kept']} kept) under {args.out}" + "".join(f"\n  {k}: {v}" for k, v in paths.items()),
                  file=sys.stderr)
            return 0
        opts = None
        opts = _options(args)
        records, paths = asyncio.run(run_llmp(opts))
    except BenchError as exc:
        return exc.report(PROG)
    except KeyboardInterrupt:
        where = opts.out if opts is not None else args.out
        print(f"{PROG}: interrupted; finished records are kept under {where}: run the same command again "
              f"(with --out {where}) to resume", file=sys.stderr)
        return 130
    solved = sum(1 for r in records if r.get("kind") == "problem" and r.get("success"))
    probs = sum(1 for r in records if r.get("kind") == "problem")
    print(f"{PROG}: {len(records)} records ({solved}/{probs} problems solved) under {opts.out}"
          + "".join(f"\n  {k}: {v}" for k, v in paths.items()), file=sys.stderr)
    if paths.get("table"):
        print(Path(paths["table"]).read_text(encoding="utf-8"))
    return 0
