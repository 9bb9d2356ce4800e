"""``tapas-mcp bench llmp``: the command line (options, ``--write-gt-script``, ``--rejudge``, the run)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from pathlib import Path

from tapas_mcp.bench.common import (
    BenchError,
    ModelConfig,
    ScriptBook,
    atomic_write_text,
    bench_settings,
    expand_configs,
    parse_float_list,
    parse_int_list,
    parse_model_spec,
)
from tapas_mcp.bench.llmp.dataset import UPSTREAM_REPO, Dataset, check_domains, default_data_dir
from tapas_mcp.bench.llmp.records import CATEGORIES, PROG, LLMPOptions
from tapas_mcp.bench.llmp.script import ground_truth_script
from tapas_mcp.bench.llmp.user import USER_MODES

__all__ = ["build_parser", "main"]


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


def _domain_list(text: str | None) -> list[str] | None:
    return None if text is None else [d.strip() for d in text.split(",") if d.strip()]


def _data(arg: str | None) -> Dataset:
    """``--data``, else the setting ``llmp_data``, else the default folder (:func:`default_data_dir`)."""
    return Dataset(arg or default_data_dir(bench_settings().llmp_data))


def _options(args: argparse.Namespace) -> LLMPOptions:
    data = _data(args.data)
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
        llm = bench_settings().llm
        if not llm.configured:
            raise BenchError(
                "no LLM is configured, so there is nothing to evaluate. Configure one with TAPAS_LLM_PROVIDER "
                "(openai | azure | anthropic), TAPAS_LLM_MODEL, TAPAS_LLM_BASE_URL (e.g. http://127.0.0.1:11434/v1 "
                "for a local Ollama) and TAPAS_LLM_API_KEY (Azure also TAPAS_LLM_API_VERSION), or an [llm] section "
                "in the config file, or pass --model name=...,provider=...,model=... (repeatable)",
                hint="for a smoke run of the mechanics without any model: --scripted FILE "
                     "(make one with --write-gt-script FILE)")
        name = llm.model or llm.provider or "env"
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
    return Path(tempfile.mkdtemp(prefix="tapas-bench-llmp-"))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # lazy: the run and the judge bring the agents and ops.llm (~1.5 s): imported when a run starts, not for --help
    from tapas_mcp.bench.llmp.judging import rejudge
    from tapas_mcp.bench.llmp.runner import run_llmp

    try:
        if args.write_gt_script:
            data = _data(args.data)
            domains = check_domains(data, _domain_list(args.domains))
            numbers = parse_int_list(args.problems, lo=0, hi=999, what="problem") if args.problems else None
            script = ground_truth_script(data, domains, numbers, probe=args.probe != "none")
            atomic_write_text(args.write_gt_script, json.dumps(script, indent=1) + "\n")
            print(f"wrote {args.write_gt_script}", file=sys.stderr)
            return 0
        if args.rejudge:
            if not args.out:
                raise BenchError("--rejudge needs --out: the directory of the run to re-judge")
            counts, paths = asyncio.run(rejudge(Path(args.out), _data(args.data), quiet=args.quiet))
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
