"""Retrieval and memory benchmarks (issue 4).

    python bench/retrieval.py                 # RAG top-1/top-3 hit rate on tests/rag/failure_cases.json
    python bench/retrieval.py --memory 1000 10000   # recall latency at N stored memories
    python bench/retrieval.py --json          # machine-readable output

RAG: every labelled failure case (error text -> expected passage id) is searched with the hybrid
retriever (tapas_mcp.rag.index.Retriever); a hit is the expected id among the top k. The index is
built in a temporary TAPAS home (the build time is reported too).
Memory: N synthetic memories are stored in a fresh embedded MemoryStore; the latency of
``recall(query, k=5)`` is measured over 50 queries (median, p95), embedding included.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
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


_SUBJECTS = ["fridge", "microwave", "block", "gripper", "tile", "crate", "truck", "robot", "door", "ball", "package", "hoist", "lamp", "drawer", "cup"]
_VERBS = ["close", "open", "stack", "paint", "carry", "heat", "lift", "charge", "clean", "lock", "deliver", "sort"]


def _synthetic(i: int, rnd: random.Random) -> str:
    s, v, o = rnd.choice(_SUBJECTS), rnd.choice(_VERBS), rnd.choice(_SUBJECTS)
    return f"for problems involving the {s} number {i}, {v} the {o} afterwards and keep the {s} safe"


def bench_memory(sizes: list[int], home: Path) -> list[dict]:
    from tapas_mcp.memory.store import MemoryStore

    rnd = random.Random(7)
    out = []
    store = MemoryStore(path=home / "memory-bench", collection="bench")
    have = 0
    for n in sorted(sizes):
        t0 = time.perf_counter()
        batch = [(_synthetic(i, rnd), None, None) for i in range(have, n)]
        for j in range(0, len(batch), 2000):
            store.store_many(batch[j : j + 2000])
        have = n
        fill_s = time.perf_counter() - t0
        queries = [f"put the {rnd.choice(_SUBJECTS)} next to the {rnd.choice(_SUBJECTS)} and {rnd.choice(_VERBS)} it" for _ in range(50)]
        store.recall(queries[0], k=5)  # warm
        lat = []
        for q in queries:
            t = time.perf_counter()
            store.recall(q, k=5, include_below=True)
            lat.append((time.perf_counter() - t) * 1000)
        lat.sort()
        out.append({"memories": store.count(), "fill_s": round(fill_s, 1), "recall_ms_median": round(statistics.median(lat), 1),
                    "recall_ms_p95": round(lat[int(0.95 * len(lat)) - 1], 1)})
    return out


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
