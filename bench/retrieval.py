"""Retrieval and memory benchmarks (issue 4).

    python bench/retrieval.py                 # RAG top-1/top-3 hit rate on tests/rag/failure_cases.json
    python bench/retrieval.py --memory 1000 10000   # recall latency at N stored memories
    python bench/retrieval.py --json          # machine-readable output

RAG: every labelled failure case (error text -> expected passage id) is searched with the hybrid
retriever (tapas_mcp.rag.index.Retriever); a hit is the expected id among the top k. The index is
built in a temporary TAPAS home (the build time is reported too).
Memory: delegated to ``tapas-mcp bench system --only memory`` (tapas_bench/system.py): N synthetic
memories in a fresh embedded MemoryStore, ``recall(query, k=5)`` over 50 queries (median, p95).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CASES = REPO / "tests" / "rag" / "failure_cases.json"


def load_cases(path: Path = CASES) -> list[dict]:
    return json.loads(path.read_text(encoding="utf-8"))["cases"]


def rag_hit_rate(retriever, cases: list[dict], k: int = 3) -> dict:
    """Top-1 and top-k hit rates and the misses (for the test and the report)."""
    top1 = topk = 0
    misses = []
    for c in cases:
        ids = [h.id for h in retriever.search(c["error"], k=k)]
        top1 += bool(ids) and ids[0] == c["expected"]
        if c["expected"] in ids:
            topk += 1
        else:
            misses.append({"id": c["id"], "expected": c["expected"], "got": ids})
    n = len(cases)
    return {"cases": n, "top1": round(top1 / n, 3), f"top{k}": round(topk / n, 3), "misses": misses}


def bench_rag(home: Path) -> dict:
    from tapas_mcp.rag.index import build_index

    t0 = time.perf_counter()
    r = build_index(path=home / "rag")
    build_s = time.perf_counter() - t0
    cases = load_cases()
    t1 = time.perf_counter()
    res = rag_hit_rate(r, cases)
    res["search_ms_mean"] = round((time.perf_counter() - t1) / len(cases) * 1000, 1)
    res["index_build_s"] = round(build_s, 1)
    res["passages"] = len(r)
    return res


def bench_memory(sizes: list[int], home: Path) -> list[dict]:
    """Recall latency at N memories: the code lives in ``tapas_bench.system`` (``bench system``)."""
    from tapas_bench.system import bench_memory as _bench

    return [{"memories": r["memories"], "fill_s": r["fill_s"], "recall_ms_median": r["p50_ms"],
             "recall_ms_p95": r["p95_ms"]} for r in _bench(sizes, home=home)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--memory", type=int, nargs="*", help="memory sizes to benchmark (e.g. 1000 10000)")
    ap.add_argument("--no-rag", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp)
        if not args.no_rag:
            report["rag"] = bench_rag(home)
        if args.memory:
            report["memory"] = bench_memory(args.memory, home)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        if "rag" in report:
            r = report["rag"]
            print(f"RAG: {r['cases']} labelled cases, {r['passages']} passages (index built in {r['index_build_s']} s)")
            print(f"  top-1 hit rate {r['top1']:.3f}, top-3 hit rate {r['top3']:.3f}, {r['search_ms_mean']} ms per search")
            for m in r["misses"]:
                print(f"  miss {m['id']}: expected {m['expected']}, got {m['got']}")
        for m in report.get("memory", []):
            print(f"memory: {m['memories']} entries, recall median {m['recall_ms_median']} ms, p95 {m['recall_ms_p95']} ms (fill {m['fill_s']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
