"""``tapas-mcp bench report``: the Markdown table (shaped like the paper's Table I), the records
JSON file and a PNG bar chart, from the records of ``bench llmp``.

``--in`` takes a run directory (its ``records/`` cache is read, so a half-finished run can be
reported) or a ``records.json`` file. The paper's reported percentages come from
``resources/benchmarks/paper_table1.json`` (transcribed from the tex, with the source lines) and
are shown beside ours for comparison; they are the paper's numbers, not ours.

Our percentage per domain and configuration is the mean over repetitions of (problems solved /
problems run) x 100, as in the paper. Per configuration and domain the report also counts the
problems whose formulation lists assumptions, the plan-intent check's verdicts
(satisfied/revised/violated/not_run), the memories applied and declined, and the median LLM calls
and tokens per problem with and without the check, against the target (<= 6 calls and <= 30k tokens
per problem at the median, the check included; scripted runs are shown as mechanics only). Duplicated problems (storage p12 = p01, tyreworld p02 = p09)
are counted, as the paper counts 20 problems, and the table says so.
"""

from __future__ import annotations

import argparse
import io
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from tapas_mcp import _data
from tapas_mcp.bench.common import (
    BenchError,
    RecordCache,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    fmt_num,
    format_duration,
    formulation_counts,
    read_json,
)

__all__ = [
    "LLMP_PAPER",
    "PAPER_TABLE",
    "TAPAS_PAPER",
    "load_paper_table",
    "load_records",
    "main",
    "render_chart",
    "render_markdown",
    "summarize",
    "write_reports",
]

PROG = "tapas-mcp bench report"
PAPER_TABLE = _data.resources("benchmarks", "paper_table1.json")
_DOMAIN_ORDER = ("barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld")
#: issue 14's cost target per LLM+P problem at the median (the plan-intent check included)
TARGET_CALLS = 6
TARGET_TOKENS = 30_000
#: the papers, cited by title and arXiv id (never by a local path)
TAPAS_PAPER = ('"Adaptive Domain Modeling with Language Models: A Multi-Agent Approach to Task Planning" '
               "(Babu, Schillinger, Asfour, 2025, arXiv:2506.19592)")
LLMP_PAPER = ('"LLM+P: Empowering Large Language Models with Optimal Planning Proficiency" '
              "(Liu et al., 2023, arXiv:2304.11477)")
_CATEGORIES = ("ok", "formulation_error", "unsolvable", "invalid_plan", "unmappable", "budget", "timeout", "llm_error")


def load_paper_table(path: str | Path | None = None) -> dict[str, Any] | None:
    """The paper's Table I as transcribed (``None`` when the file is not there: not installed editable)."""
    p = Path(path) if path else PAPER_TABLE
    return read_json(p) if p.is_file() else None


def load_records(source: str | Path) -> list[dict]:
    """Records from a run directory (``records/`` cache first, else ``records.json``) or a JSON file."""
    src = Path(source)
    if src.is_dir():
        if (src / "records").is_dir():
            recs = RecordCache(src / "records").all()
        elif (src / "records.json").is_file():
            recs = _records_of(read_json(src / "records.json"), src / "records.json")
        else:
            raise BenchError(f"{src} holds neither records/ nor records.json", hint="pass a bench llmp --out directory")
    elif src.is_file():
        recs = _records_of(read_json(src), src)
    else:
        raise BenchError(f"{src} does not exist")
    recs = [r for r in recs if isinstance(r, dict) and r.get("kind") in ("domain", "problem")]
    if not recs:
        raise BenchError(f"no benchmark records in {src}")
    return recs


def _records_of(data: Any, where: Path) -> list[dict]:
    if isinstance(data, dict) and isinstance(data.get("records"), list):
        return data["records"]
    if isinstance(data, list):
        return data
    raise BenchError(f"{where}: expected a list of records or {{'records': [...]}}")


def _domain_key(d: str) -> tuple[int, str]:
    return (_DOMAIN_ORDER.index(d) if d in _DOMAIN_ORDER else len(_DOMAIN_ORDER), d)


def summarize(records: list[dict]) -> dict[str, Any]:
    """Per configuration and domain: % solved (mean over repetitions), counts, categories, costs."""
    configs: list[str] = []
    domains: set[str] = set()
    solved: dict[tuple[str, str, int], list[bool]] = defaultdict(list)
    gen: dict[tuple[str, str], list[bool]] = defaultdict(list)
    cats: dict[str, dict[str, int]] = defaultdict(lambda: dict.fromkeys(_CATEGORIES, 0))
    cost: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    scripted: dict[str, bool] = {}
    flags: dict[str, set[str]] = defaultdict(set)
    asked: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])  # (config, domain) -> [asked, problems]
    failures: list[dict] = []
    problems: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        c, d = r["config"], r["domain"]
        if c not in configs:
            configs.append(c)
        scripted[c] = scripted.get(c, False) or bool(r.get("scripted"))
        domains.add(d)
        k = cost[c]
        k["records"] += 1
        k["llm_calls"] += r.get("llm_calls") or 0
        k["tokens"] += r.get("tokens") or 0
        k["wall_s"] += r.get("wall_s") or 0.0
        k["planner_s"] += r.get("planner_s") or 0.0
        k["critic_iterations"] += r.get("critic_iterations") or 0
        up = r.get("upstream_requests") or {}
        k["requests_applied"] += up.get("applied", 0)
        k["requests_rejected"] += up.get("rejected", 0) + up.get("failed", 0) + up.get("refused_recursion_limit", 0)
        if (r.get("llm_usage") or {}).get("estimated"):
            k["tokens_estimated"] = 1
        if r["kind"] == "domain":
            gen[(c, d)].append(bool(r.get("success")))
            continue
        solved[(c, d, int(r.get("repetition") or 1))].append(bool(r.get("success")))
        problems[(c, d)].append(r)
        asked[(c, d)][0] += bool(r.get("asked_user"))
        asked[(c, d)][1] += 1
        if not r.get("success"):
            failures.append(r)
        cats[c][r.get("category") or "formulation_error"] = cats[c].get(r.get("category") or "formulation_error", 0) + 1
        k["problems"] += 1
        if r.get("duplicate_of"):
            flags[d].add(f"p{int(r['problem']):02d} = p{int(r['duplicate_of']):02d}")
        if r.get("gt_domain"):
            flags["_gt_domain"].add(c)
    pct: dict[tuple[str, str], dict[str, Any]] = {}
    for c in configs:
        for d in domains:
            reps = sorted(rep for (cc, dd, rep) in solved if cc == c and dd == d)
            if not reps:
                continue
            per = [100.0 * sum(solved[(c, d, rep)]) / len(solved[(c, d, rep)]) for rep in reps]
            pct[(c, d)] = {"percent": sum(per) / len(per), "repetitions": len(reps),
                           "problems": max(len(solved[(c, d, rep)]) for rep in reps),
                           "solved": sum(sum(solved[(c, d, rep)]) for rep in reps)}
    return {"configs": configs, "domains": sorted(domains, key=_domain_key), "percent": pct, "generation": gen,
            "categories": cats, "costs": cost, "scripted": scripted, "flags": flags, "asked": asked,
            "failures": failures, "formulation": {k: formulation_counts(v) for k, v in problems.items()}}


def render_markdown(records: list[dict], paper: dict[str, Any] | None = None) -> str:
    s = summarize(records)
    configs, domains = s["configs"], s["domains"]
    paper_cols = list((paper or {}).get("comparison_columns") or [])
    rows = (paper or {}).get("rows") or {}
    out = ["# LLM+P benchmark: problems solved (%)", ""]
    if any(s["scripted"].values()):
        out += [("> **Scripted run**: the replies came from a script (a smoke test of the mechanics). These "
                 "numbers say nothing about any model."), ""]
    head = ["Domain"] + [f"Gen. status ({c})" for c in configs if any(k[0] == c for k in s["generation"])]
    head += [f"**{c}** (ours)" for c in configs] + [f"{p} (paper)" for p in paper_cols]
    out.append("| " + " | ".join(head) + " |")
    out.append("|" + "|".join(["---"] + [":---:"] * (len(head) - 1)) + "|")
    sums: dict[str, list[float]] = defaultdict(list)
    for d in domains:
        cells = [d.capitalize()]
        for c in configs:
            if not any(k[0] == c for k in s["generation"]):
                continue
            g = s["generation"].get((c, d))
            cells.append("–" if not g else f"{'✓' if all(g) else '✗' if not any(g) else '½'} ({sum(g)}/{len(g)})")
        for c in configs:
            e = s["percent"].get((c, d))
            cells.append("–" if e is None else f"{fmt_num(e['percent'])} ({e['solved']}/{e['problems'] * e['repetitions']})")
            if e is not None:
                sums[c].append(e["percent"])
        for p in paper_cols:
            v = (rows.get(d) or {}).get("values", {}).get(p)
            cells.append("–" if v is None else fmt_num(float(v)))
            if v is not None:
                sums["paper:" + p].append(float(v))
        out.append("| " + " | ".join(cells) + " |")
    mean = ["**Mean**"] + ["" for c in configs if any(k[0] == c for k in s["generation"])]
    mean += [fmt_num(sum(sums[c]) / len(sums[c])) if sums[c] else "–" for c in configs]
    mean += [fmt_num(sum(sums["paper:" + p]) / len(sums["paper:" + p])) if sums["paper:" + p] else "–"
             for p in paper_cols]
    out.append("| " + " | ".join(mean) + " |")
    out.append("")
    out.append("Ours: mean over repetitions of the % of the problems run that were solved, i.e. that have a plan "
               "valid in the ground-truth domain and problem (tyreworld: `domain_validation.pddl`, as LLM+P); "
               "(solved/records) in brackets. The mean row averages the domains shown.")
    if paper:
        out.append(f"Paper columns: Table I of {TAPAS_PAPER}; {paper.get('metric', '')}; LLM+P is "
                   f"{LLMP_PAPER}. They are the papers' reported numbers, shown for comparison, not results of "
                   "this run.")
    dup = {d: sorted(v) for d, v in s["flags"].items() if not d.startswith("_")}
    if dup:
        out.append("Duplicates counted (as the paper counts 20 problems): "
                   + "; ".join(f"{d}: {', '.join(v)}" for d, v in sorted(dup.items())) + ".")
    if s["flags"].get("_gt_domain"):
        out.append("Configurations run with the ground-truth domain (`--gt-domain`): "
                   + ", ".join(sorted(s["flags"]["_gt_domain"])) + ".")
    out += ["", "## Failure categories (problem records)", ""]
    out.append("| Configuration | " + " | ".join(_CATEGORIES) + " |")
    out.append("|---|" + "|".join([":---:"] * len(_CATEGORIES)) + "|")
    for c in configs:
        out.append(f"| {c} | " + " | ".join(str(s["categories"][c].get(k, 0)) for k in _CATEGORIES) + " |")
    out += ["", "## Questions to the user (problem records in which an agent asked)", ""]
    users = sorted({str(r.get("user") or "none") for r in records if r.get("kind") == "problem"})
    out.append("Answered by the simulated user: " + (", ".join(f"`--user {u}`" for u in users) or "-")
               + " (defaults: 'not stated, use the natural default'; oracle: an LLM that sees the ground truth; "
                 "none: the record ends).")
    out.append("")
    out.append("| Domain | " + " | ".join(configs) + " |")
    out.append("|---|" + "|".join([":---:"] * len(configs)) + "|")
    for d in domains:
        cells = []
        for c in configs:
            a = s["asked"].get((c, d))
            cells.append("–" if not a else f"{a[0]}/{a[1]}")
        out.append(f"| {d.capitalize()} | " + " | ".join(cells) + " |")
    out += _formulation_tables(s)
    out += _shared_domain_table(records)
    out += ["", "## Failed problem records", ""]
    if not s["failures"]:
        out.append("None.")
    else:
        out.append("| Configuration | Domain | Problem | Rep. | Category | First failing step / unmet goals / reason "
                   "(ground-truth terms) |")
        out.append("|---|---|---|---:|---|---|")
        for r in s["failures"][:200]:
            out.append(f"| {r['config']} | {r['domain']} | p{int(r.get('problem') or 0):02d} | "
                       f"{r.get('repetition') or 1} | {r.get('category')} | {_failure_text(r)} |")
        if len(s["failures"]) > 200:
            out.append(f"\n({len(s['failures']) - 200} more in records.json)")
    out += ["", "## Costs (all records: stage 1 and stage 2)", ""]
    out.append("| Configuration | records | problems | LLM calls | tokens | critic iterations | upstream requests "
               "applied / rejected | wall time | planner time |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for c in configs:
        k = s["costs"][c]
        tok = f"{int(k['tokens'])}" + (" (est.)" if k.get("tokens_estimated") else "")
        out.append(f"| {c} | {int(k['records'])} | {int(k['problems'])} | {int(k['llm_calls'])} | {tok} | "
                   f"{int(k['critic_iterations'])} | {int(k['requests_applied'])} / {int(k['requests_rejected'])} | "
                   f"{format_duration(k['wall_s'])} | {k['planner_s']:.1f} s |")
    out.append("")
    return "\n".join(out)


def _formulation_tables(s: dict[str, Any]) -> list[str]:
    """Assumptions, the plan-intent check and memories; the median cost per problem vs the target."""
    keys = [(c, d) for c in s["configs"] for d in s["domains"] if (c, d) in s["formulation"]]
    out = ["", "## Assumptions, plan-intent check and memories (problem records)", "",
           "| Configuration | Domain | problems | with assumptions | intent satisfied / revised / violated / not_run "
           "| memories applied / declined |", "|---|---|---:|---:|:---:|:---:|"]
    for c, d in keys:
        f = s["formulation"][(c, d)]
        v = f["intent"]
        out.append(f"| {c} | {d.capitalize()} | {f['problems']} | {f['with_assumptions']} | {v['satisfied']} / "
                   f"{v['revised']} / {v['violated']} / {v['not_run']} | {f['memories_applied']} / "
                   f"{f['memories_declined']} |")
    out += ["", "Revised: a requirement of the text was violated, the Goal Generator revised the goal and the "
                "plan judged is the revised one; not_run: the check was off (`TAPAS_AGENT_INTENT_CHECK=0`), no plan "
                "was found, or the checker failed (the records' `intent_check.note` says which).",
            "", "## LLM cost per problem (median over problem records)", "",
            f"| Configuration | Domain | problems | LLM calls | tokens | LLM calls without the check | tokens without "
            f"the check | target (≤ {TARGET_CALLS} calls, ≤ {TARGET_TOKENS // 1000}k tokens, check included) |",
            "|---|---|---:|---:|---:|---:|---:|:---:|"]
    excludes: set[str] = set()
    for c, d in keys:
        f = s["formulation"][(c, d)]
        if f["without_check_excludes"]:
            excludes.update(f["without_check_excludes"].split("; "))
        if s["scripted"].get(c):
            target = "– (scripted: mechanics only)"
        elif f["median_llm_calls"] is None:
            target = "–"
        else:
            met = f["median_llm_calls"] <= TARGET_CALLS and (f["median_tokens"] or 0) <= TARGET_TOKENS
            target = "met" if met else "not met"
        out.append(f"| {c} | {d.capitalize()} | {f['problems']} | {fmt_num(f['median_llm_calls'])} | "
                   f"{fmt_num(f['median_tokens'])} | {fmt_num(f['median_llm_calls_without_check'])} | "
                   f"{fmt_num(f['median_tokens_without_check'])} | {target} |")
    out.append("")
    out.append("Without the check: the record's calls and tokens minus "
               + (" / ".join(sorted(excludes)) if excludes else "the check's calls") + ".")
    if any(s["scripted"].get(c) for c in s["configs"]):
        out.append("Scripted configurations: the calls count the benchmark's mechanics and the tokens are the "
                   "scripted backend's estimates; neither is a model's cost, and the target is judged on real-model "
                   "runs only.")
    return out


def _shared_domain_table(records: list[dict]) -> list[str]:
    """Stage 2 on shared domains: per stage-1 domain, each version the problems started from (which
    problem's fix made it) and the success rate on it, and the changes the problems proposed."""
    rows: dict[tuple, list[dict]] = {}
    for r in records:
        sd = r.get("shared_domain") if r.get("kind") == "problem" else None
        if sd:
            rows.setdefault((r.get("config"), r.get("domain"), r.get("repetition") or 1, sd.get("version") or 0,
                             sd.get("made_by") or "-"), []).append(r)
    if not rows:
        return []
    out = ["", "## Shared domains (stage 2: each problem starts from the newest accepted version)", "",
           "| Configuration | Domain | Rep. | Version | Made by | Problems | Solved | Changes proposed (accepted / "
           "rejected / conflict) |", "|---|---|---:|---:|---|---:|---:|---:|"]
    for (c, d, rep, v, by), recs in sorted(rows.items(), key=lambda kv: tuple(map(str, kv[0][:3])) + kv[0][3:4]):
        changes = [ch for r in recs for ch in (r["shared_domain"].get("changes") or [])]
        counts = " / ".join(str(sum(ch.get("status") == k for ch in changes)) for k in ("accepted", "rejected"))
        solved = sum(bool(r.get("success")) for r in recs)
        out.append(f"| {c} | {d} | {rep} | {v} | {by} | {len(recs)} | {solved} ({100 * solved / len(recs):.0f} %) | "
                   f"{counts} |")
    out.append("")
    out.append("Version 1 is the stage-1 domain; a later version is the checked fix of the problem named (its "
               "other workspaces' plans re-validated, `TAPAS_DOMAIN_UPDATES=auto`). `--frozen-domain` runs every "
               "problem on its own copy (the paper's protocol).")
    return out


def _failure_text(r: dict) -> str:
    """The first failing step or the unmet goals (in ground-truth names), else the reason."""
    f = r.get("failure") or {}
    parts = []
    if f.get("first_failing_step"):
        parts.append(f"step {f['first_failing_step']}")
    if f.get("unmet_goals"):
        goals = f["unmet_goals"]
        parts.append("unmet goals: " + ", ".join(goals[:5]) + (" ..." if len(goals) > 5 else ""))
    if not parts:
        parts.append(str(f.get("detail") or r.get("reason") or "-"))
    text = "; ".join(parts).replace("|", "\\|").replace("\n", " ")
    return text[:300] + ("..." if len(text) > 300 else "")


def render_chart(records: list[dict], path: str | Path, paper: dict[str, Any] | None = None) -> Path:
    """Grouped bar chart (domains x configurations, paper columns hatched). matplotlib, Agg, lazy."""
    import matplotlib  # heavy: only when a chart is drawn

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    s = summarize(records)
    domains, configs = s["domains"], s["configs"]
    paper_cols = list((paper or {}).get("comparison_columns") or [])
    rows = (paper or {}).get("rows") or {}
    series = [(f"{c} (ours)", [(s["percent"].get((c, d)) or {}).get("percent") for d in domains], False)
              for c in configs]
    series += [(f"{p} (paper)", [(rows.get(d) or {}).get("values", {}).get(p) for d in domains], True)
               for p in paper_cols]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(domains) + 2), 4.2), dpi=110)
    width = 0.8 / max(1, len(series))
    for i, (label, vals, hatched) in enumerate(series):
        xs = [j + (i - (len(series) - 1) / 2) * width for j in range(len(domains))]
        ys = [v if v is not None else 0 for v in vals]
        ax.bar(xs, ys, width * 0.95, label=label, hatch="//" if hatched else None, alpha=0.55 if hatched else 0.95,
               edgecolor="black", linewidth=0.4)
    ax.set_xticks(range(len(domains)))
    ax.set_xticklabels([d.capitalize() for d in domains], rotation=20)
    ax.set_ylim(0, 105)
    ax.set_ylabel("problems solved (%)")
    title = "LLM+P domains: problems solved"
    if any(s["scripted"].values()):
        title += " (SCRIPTED smoke run: no model claim)"
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.22))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def write_reports(records: list[dict], out_dir: str | Path, *, paper: dict[str, Any] | None = None,
                  chart: bool = True) -> dict[str, Path]:
    """``table.md``, ``records.json`` and ``chart.png`` under ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    paper = paper if paper is not None else load_paper_table()
    records = sorted(records, key=lambda r: (str(r.get("config")), _domain_key(str(r.get("domain"))),
                                             r.get("kind") != "domain", r.get("problem") or 0, r.get("repetition") or 0))
    paths = {
        "table": atomic_write_text(out_dir / "table.md", render_markdown(records, paper)),
        "records": atomic_write_json(out_dir / "records.json", {"schema": "tapas-bench-llmp-records/1",
                                                                 "records": records}),
    }
    if chart:
        paths["chart"] = render_chart(records, out_dir / "chart.png", paper)
    return paths


def _check_distinct(records: list[dict]) -> None:
    """Merged runs must not hold the same record twice (a configuration name reused)."""
    seen: dict[tuple, str] = {}
    for r in records:
        key = (r.get("config"), r.get("domain"), r.get("kind"), r.get("problem"), r.get("repetition"))
        fp = str(r.get("config_fingerprint"))
        if key in seen:
            raise BenchError(f"the inputs both hold {key[0]} {key[1]} {key[2]} {key[3] or ''} r{key[4]}"
                             + (" with different settings" if seen[key] != fp else ""),
                             hint="merge runs of distinct configuration names")
        seen[key] = fp


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description="Re-render the Markdown table (shaped like the paper's "
                                "Table I), records.json and chart.png from benchmark records.")
    p.add_argument("--in", dest="source", required=True, action="append",
                   help="a bench llmp --out directory, or a records.json file; repeat to put several runs "
                        "(e.g. one per model) in one table")
    p.add_argument("--out", default=None, help="where to write (default: the (first) input directory)")
    p.add_argument("--no-chart", action="store_true", help="skip the PNG chart")
    p.add_argument("--paper", default=None, help="paper table JSON (default resources/benchmarks/paper_table1.json)")
    args = p.parse_args(argv)
    try:
        records = [r for src in args.source for r in load_records(src)]
        if len(args.source) > 1:
            _check_distinct(records)
        src = Path(args.source[0])
        out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
        paper = load_paper_table(args.paper)
        paths = write_reports(records, out, paper=paper, chart=not args.no_chart)
    except BenchError as exc:
        return exc.report(PROG)
    print(Path(paths["table"]).read_text(encoding="utf-8"))
    print("\n".join(f"{k}: {v}" for k, v in paths.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

