"""``tapas-mcp bench reliability``: load, crash-restart, provider-fault and soak figures (plus H5's
hostile-input figures when :mod:`tapas_bench.hostile` is present).

Everything here drives the real server as a separate process over streamable HTTP on 127.0.0.1,
the way a client on the network would; the tests in ``tests/reliability`` call the same scenario

Everything here drives the real server as a separate process over streamable HTTP on 127.0.0.1,
the way a client on the network would; the tests in ``tests/reliability`` call the same scenario
functions with smaller parameters and assert on their results. The parts: :mod:`.server` (the
harness), :mod:`.load` (load, busy), :mod:`.crash` (kill -9, world exit), :mod:`.faults` (LLM
provider faults), :mod:`.cancel` (cancellation, soak); this module is the benchmark's command line.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from tapas_bench.reliability.cancel import run_cancel, run_cancel_queued, run_soak
from tapas_bench.reliability.crash import run_crash, run_world_exit
from tapas_bench.reliability.faults import run_connect_faults, run_faults
from tapas_bench.reliability.load import run_busy, run_load
from tapas_mcp.bench.common import atomic_write_json, atomic_write_text, machine_info

SECTIONS = ("hostile", "load", "busy", "crash", "faults", "cancel", "soak")


def _hostile(fuzz: int, stdio: int) -> dict:
    try:
        from tapas_bench.hostile.fuzz import run_fuzz  # optional: the benchmark runs without it
        from tapas_bench.hostile.payloads import run_payloads
    except ImportError:
        return {"skipped": "tapas_bench.hostile is not available"}
    out: dict[str, Any] = {"payloads": run_payloads()}
    if fuzz:
        out["fuzz"] = run_fuzz(fuzz, stdio_cases=stdio)
    return out


def summary_lines(fig: dict) -> list[str]:
    """The figures as short lines (printed and put into the Markdown report)."""
    lines: list[str] = []
    m = fig.get("machine", {})
    lines.append(f"machine: {m.get('cpus')} CPUs ({m.get('cpu', '?')}), load average at start "
                 f"{fig.get('loadavg_start')}, at end {fig.get('loadavg_end')}")
    h = fig.get("hostile")
    if h and "skipped" not in h:
        p = h["payloads"]
        lines.append(f"hostile payloads: {p['payloads']} payloads in {p['classes']} classes, {p['runs']} runs, "
                     f"{p['contained']} contained, {len(p['not_contained'])} not contained "
                     f"({len(p.get('known_findings', []))} known findings)")
        if "fuzz" in h:
            f = h["fuzz"]
            lines.append(f"fuzz: {f['cases']} cases in-process + {f.get('cases_stdio', 0)} over stdio, {f['tools']} "
                         f"tools, {f['bad']} bad answers, {len(f['integrity_problems'])} integrity problems")
    elif h:
        lines.append(f"hostile: skipped ({h['skipped']})")
    if "load" in fig:
        lo = fig["load"]
        lines.append(f"load: {lo['clients']} concurrent MCP clients over streamable HTTP (max_concurrency "
                     f"{lo['max_concurrency']}), {lo['distinct_workspaces']} workspaces, {len(lo['problems'])} "
                     f"crossings/problems, {lo['busy_retries']} busy answers retried, wall {lo['wall_s']} s")
        for tool, row in lo["latency"].items():
            lines.append(f"  {tool:24} n={row['n']:3}  p50 {row['p50_s']:.3f} s  p95 {row['p95_s']:.3f} s  "
                         f"max {row['max_s']:.3f} s")
    if "busy" in fig:
        b = fig["busy"]
        lines.append(f"busy: max_concurrency 1, {b['calls']} concurrent heavy calls -> {b['ran']} ran, {b['busy']} "
                     f"answered 'busy' (p50 after {b['busy_answer_s']} s); afterwards light call ok="
                     f"{b['light_call_ok']}, heavy call {b['heavy_call_after']}")
    if "crash" in fig:
        c = fig["crash"]
        lines.append(f"crash-restart: {c['cycles']} kill -9 cycles mid-write, {c['cycles_with_zero_loss']} with zero "
                     f"loss, {c['confirmed_versions']} confirmed versions all intact, {len(c['failures'])} failures, "
                     f"restart p50 {c['restart_p50_s']} s")
        for r in (c.get("world_exit") or {}).get("rows", []):
            lines.append(f"  world process after {r['how']}: {r['world_procs']} started, {len(r['left'])} left "
                         f"(gone in {r['gone_s']} s)")
    if "faults" in fig:
        f = fig["faults"]
        lines.append(f"provider faults: {f['survived']}/{f['cases']} cases survived (bounded retries, structured "
                     f"error, workspace at its last good version)")
        for r in f["rows"]:
            lines.append(f"  {r['case']:22} -> {r['outcome']:5} {r['code']!s:18} requests={r['provider_requests']} "
                         f"{r['seconds']} s")
    if "cancel" in fig:
        c = fig["cancel"]
        lines.append(f"cancel: {c['stopped']}/{c['cases']} ways of cancelling stopped the job processes")
        for r in c["rows"]:
            lines.append(f"  {r['case']:34} jobs={r['jobs']} left={len(r['left'])} gone in {r['gone_s']} s")
        q = c.get("queued")
        if q:
            lines.append(f"  cancelled while queued: lingering jobs {len(q['lingering_jobs'])}, next call "
                         f"{q['next_call_s']} s")
    if "soak" in fig:
        s = fig["soak"]
        lines.append(f"soak: {s['duration_s']} s, {s['clients']} clients, {s['calls']} mixed calls, "
                     f"{s['unexpected_count']} unexpected answers; leaked jobs {len(s['leaked_jobs'])}, temp files "
                     f"{len(s['tmp_leaked'])}, home files {len(s['home_new_files'])}; server RSS {s['rss_start_mb']} "
                     f"-> {s['rss_end_mb']} MB (max {s['rss_max_mb']}), process tree {s['tree_rss_start_mb']} -> "
                     f"{s['tree_rss_end_mb']} MB; processes after SIGTERM {len(s['procs_after_stop'])}")
    return lines


def _clean(fig: dict) -> bool:
    ok = True
    h = fig.get("hostile") or {}
    if "payloads" in h:
        ok &= all(o.get("xfail") for o in h["payloads"]["not_contained"])
    if "fuzz" in h:
        ok &= h["fuzz"]["bad"] == 0 and not h["fuzz"]["integrity_problems"]
    if "load" in fig:
        ok &= not fig["load"]["problems"] and fig["load"]["server_alive"]
    if "busy" in fig:
        ok &= fig["busy"]["busy"] >= 1 and fig["busy"]["server_alive"]
    if "crash" in fig:
        ok &= not fig["crash"]["failures"] and fig["crash"].get("world_exit", {}).get("ok", True)
    if "faults" in fig:
        ok &= fig["faults"]["survived"] == fig["faults"]["cases"]
    if "cancel" in fig:
        ok &= fig["cancel"]["stopped"] == fig["cancel"]["cases"] and not fig["cancel"]["queued"]["lingering_jobs"]
    if "soak" in fig:
        s = fig["soak"]
        ok &= not (s["unexpected_count"] or s["leaked_jobs"] or s["tmp_leaked"] or s["home_new_files"]
                   or s["procs_after_stop"])
    return bool(ok)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="tapas-mcp bench reliability",
        description="Reliability figures against the real server over streamable HTTP on 127.0.0.1: hostile "
                    "payloads and fuzzing (bench hostile), concurrent clients, the busy limit, kill -9 "
                    "mid-write, LLM provider faults (local fake provider), cancellation, and a soak.")
    ap.add_argument("--out", default="bench-out/reliability", help="output directory (reliability.json, .md)")
    ap.add_argument("--only", default="", help=f"comma-separated sections (default all: {','.join(SECTIONS)})")
    ap.add_argument("--clients", type=int, default=20, help="concurrent MCP clients in the load test")
    ap.add_argument("--max-concurrency", type=int, default=8, help="TAPAS_MAX_CONCURRENCY for the load test")
    ap.add_argument("--crash-cycles", type=int, default=20, help="kill -9 / restart cycles")
    ap.add_argument("--soak-s", type=float, default=180.0, help="soak duration in seconds")
    ap.add_argument("--soak-clients", type=int, default=3)
    ap.add_argument("--fuzz", type=int, default=300, help="fuzz cases (bench hostile; 0: none)")
    ap.add_argument("--stdio", type=int, default=0, help="fuzz cases over real stdio (bench hostile)")
    ap.add_argument("--quick", action="store_true", help="CI smoke: 4 clients, 2 cycles, 10 s soak, 30 fuzz cases, "
                                                        "no payload corpus")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    sections = [s for s in a.only.split(",") if s] or list(SECTIONS)
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        ap.error(f"unknown sections {unknown}; known: {', '.join(SECTIONS)}")
    if a.quick:
        a.clients, a.crash_cycles, a.soak_s, a.fuzz = min(a.clients, 4), min(a.crash_cycles, 2), min(a.soak_s, 10), \
            min(a.fuzz, 30)
        if not a.only:
            sections = [s for s in sections if s != "hostile"]
    fig: dict[str, Any] = {"machine": machine_info(), "loadavg_start": os.getloadavg(),
                           "args": {k: v for k, v in vars(a).items()}, "seconds": {}}
    out = Path(a.out)
    with tempfile.TemporaryDirectory(prefix="tapas-reliability-") as tmp:
        work = Path(tmp)
        steps = {
            "hostile": lambda: _hostile(a.fuzz, a.stdio),
            "load": lambda: run_load(work / "load", clients=a.clients, max_concurrency=a.max_concurrency),
            "busy": lambda: run_busy(work / "busy"),
            "crash": lambda: {**run_crash(work / "crash", cycles=a.crash_cycles, seed=a.seed),
                              "world_exit": run_world_exit(work / "world")},
            "faults": lambda: _faults(work / "faults"),
            "cancel": lambda: {**run_cancel(work / "cancel"), "queued": run_cancel_queued(work / "queued")},
            "soak": lambda: run_soak(work / "soak", duration_s=a.soak_s, clients=a.soak_clients, seed=a.seed),
        }
        for name in sections:
            print(f"[reliability] {name} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            try:
                fig[name] = steps[name]()
            except Exception as exc:  # noqa: BLE001 - one broken section must not hide the others
                fig[name + "_error"] = repr(exc)[:500]
                print(f"[reliability] {name} failed: {exc!r}", file=sys.stderr)
            fig["seconds"][name] = round(time.perf_counter() - t0, 1)
    fig["loadavg_end"] = os.getloadavg()
    clean = _clean(fig) and not any(k.endswith("_error") for k in fig)
    lines = summary_lines(fig)
    lines += [f"{k}: FAILED: {v}" for k, v in fig.items() if k.endswith("_error")]
    lines.append("section seconds: " + ", ".join(f"{k} {v}" for k, v in fig["seconds"].items()))
    lines.append("result: " + ("all clean" if clean else "FINDINGS (see reliability.json)"))
    print("\n".join(lines))
    atomic_write_json(out / "reliability.json", fig)
    atomic_write_text(out / "reliability.md", "# tapas-mcp bench reliability\n\n```\n" + "\n".join(lines) + "\n```\n")
    return 0 if clean else 1


def _faults(work: Path) -> dict:
    f = run_faults(work / "fake")
    c = run_connect_faults(work / "connect")
    return {"cases": f["cases"] + c["cases"], "survived": f["survived"] + c["survived"], "rows": f["rows"] + c["rows"],
            "server_alive": f["server_alive"], "key_in_server_log": f["key_in_server_log"]}
