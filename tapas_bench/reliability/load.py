"""Load and busy: many clients at once (latency percentiles, every call answered or ``busy``), and
the ``busy`` answer when heavy calls exceed ``max_concurrency``."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import anyio
from mcp import Client

from tapas_bench.reliability.server import (
    BW_PDDL_DOMAIN,
    BW_PDDL_PROBLEM,
    ServerProc,
    bw_domain,
    bw_goal,
    bw_init,
    bw_names,
    structured,
)


def pct_or_none(values: list[float], q: float) -> float | None:
    if not values:
        return None
    v = sorted(values)
    k = min(len(v) - 1, max(0, round(q * (len(v) - 1))))
    return round(v[k], 4)


def latency_table(samples: dict[str, list[float]]) -> dict[str, dict[str, Any]]:
    return {tool: {"n": len(v), "p50_s": pct_or_none(v, 0.5), "p95_s": pct_or_none(v, 0.95), "max_s": round(max(v), 4) if v else None}
            for tool, v in sorted(samples.items())}


def _is_busy(data: dict) -> bool:
    return (data.get("error") or {}).get("code") == "busy"


async def _call_retrying_busy(client: Any, tool: str, args: dict, stats: dict, *, max_tries: int = 200) -> dict:
    """Call ``tool``; a structured ``busy`` answer is counted and retried after a short pause."""
    for _ in range(max_tries):
        t0 = time.perf_counter()
        res = await client.call_tool(tool, args)
        dt = time.perf_counter() - t0
        data = structured(res)
        if res.is_error and _is_busy(data):
            stats["busy"] += 1
            await anyio.sleep(0.2)
            continue
        stats["latency"].setdefault(tool, []).append(dt)
        return {"is_error": bool(res.is_error), **data}
    raise AssertionError(f"{tool}: still busy after {max_tries} tries")


def _words(text: str) -> set[str]:
    return set(re.findall(r"[A-Za-z0-9_]+", text))


async def _load_client(url: str, tag: str, all_tags: list[str], stats: dict, has_translate: bool) -> dict:
    """formulate (client-authored code) -> solve -> translate_plan (or get_workspace) for one workspace."""
    own = set(bw_names(tag))
    others = {n for t in all_tags if t != tag for n in bw_names(t)}
    problems: list[str] = []
    async with Client(url) as client:
        out = await _call_retrying_busy(client, "generate_domain", {"code": bw_domain(), "reason": tag}, stats)
        ws = out.get("workspace")
        if out["is_error"] or not out.get("accepted"):
            return {"tag": tag, "workspace": ws, "problems": [f"domain: {out}"]}
        for tool, code in (("generate_initial_state", bw_init(tag)), ("generate_goal", bw_goal(tag))):
            out = await _call_retrying_busy(client, tool, {"workspace": ws, "code": code}, stats)
            if out["is_error"] or not out.get("accepted") or out.get("workspace") != ws:
                problems.append(f"{tool}: {str(out)[:300]}")
        out = await _call_retrying_busy(client, "solve", {"workspace": ws}, stats)
        result = out.get("result") or {}
        if out.get("workspace") != ws or result.get("status") != "solved":
            problems.append(f"solve: {str(out)[:300]}")
        args = {a for step in result.get("plan", []) for a in step.get("args", [])}
        if not args or not args <= own:
            problems.append(f"plan of {tag} names objects {sorted(args - own)} that are not its own")
        if not (result.get("validation") or {}).get("valid"):
            problems.append(f"plan of {tag} not validated: {result.get('validation')}")
        if has_translate:
            out = await _call_retrying_busy(client, "translate_plan", {"workspace": ws}, stats)
            if out["is_error"] or out.get("workspace", ws) != ws:
                problems.append(f"translate_plan: {str(out)[:300]}")
            text = json.dumps({k: v for k, v in out.items() if k != "workspace"})
            if not (_words(text) & own):
                problems.append(f"translate_plan of {tag} names none of its objects: {text[:200]}")
        else:
            out = await _call_retrying_busy(client, "get_workspace", {"workspace": ws}, stats)
            text = json.dumps(out)
        leaked = _words(text) & others
        if leaked:
            problems.append(f"{'translate_plan' if has_translate else 'get_workspace'} of {tag} shows {sorted(leaked)}")
        plan_res = await client.read_resource(f"tapas://workspaces/{ws}/plan")
        plan_text = "".join(getattr(c, "text", "") for c in plan_res.contents)
        if not (_words(plan_text) & own) or (_words(plan_text) & others):
            problems.append(f"plan resource of {tag}: {plan_text[:200]!r}")
    return {"tag": tag, "workspace": ws, "problems": problems, "plan_len": len(result.get("plan", []))}


def run_load(workdir: Path, *, clients: int = 20, max_concurrency: int = 8, start_timeout: float = 90.0) -> dict:
    """``clients`` concurrent MCP clients over streamable HTTP, one workspace each."""
    tags = [f"c{i:02d}" for i in range(clients)]
    stats: dict[str, Any] = {"busy": 0, "latency": {}}
    with ServerProc(Path(workdir) / "home", env_extra={"TAPAS_MAX_CONCURRENCY": str(max_concurrency)}) as srv:

        async def main() -> tuple[list[dict], bool]:
            async with Client(srv.url) as c:
                names = {t.name for t in (await c.list_tools()).tools}
            has_translate = "translate_plan" in names
            results: list[dict] = [{} for _ in tags]

            async def one(i: int) -> None:
                try:
                    results[i] = await _load_client(srv.url, tags[i], tags, stats, has_translate)
                except Exception as exc:  # noqa: BLE001 - a client crash is a finding, not a harness error
                    results[i] = {"tag": tags[i], "workspace": None, "problems": [f"client error: {exc!r}"]}

            async with anyio.create_task_group() as tg:
                for i in range(len(tags)):
                    tg.start_soon(one, i)
            return results, has_translate

        t0 = time.perf_counter()
        results, has_translate = anyio.run(main)
        wall = time.perf_counter() - t0
        alive = srv.proc.poll() is None
    workspaces = [r.get("workspace") for r in results]
    return {
        "clients": clients, "max_concurrency": max_concurrency, "wall_s": round(wall, 2),
        "busy_retries": stats["busy"], "translate_tool": "translate_plan" if has_translate else "get_workspace",
        "distinct_workspaces": len({w for w in workspaces if w}),
        "problems": [p for r in results for p in r.get("problems", [])],
        "server_alive": alive, "latency": latency_table(stats["latency"]),
    }


def run_busy(workdir: Path, *, calls: int = 6, hold_s: int = 4) -> dict:
    """max_concurrency=1 and ``calls`` concurrent heavy calls that each hold the slot ~``hold_s``:
    the excess gets a structured ``busy`` error (no queue collapse) and the server keeps answering."""
    env = {"TAPAS_MAX_CONCURRENCY": "1", "TAPAS_SANDBOX_CPU_S": str(hold_s), "TAPAS_SANDBOX_WALL_S": str(hold_s + 2)}
    with ServerProc(Path(workdir) / "home", env_extra=env) as srv:

        async def main() -> dict:
            outcomes: list[dict] = []
            async with Client(srv.url) as c:
                ws = structured(await c.call_tool("generate_domain", {"code": bw_domain()}))["workspace"]

                async def one() -> None:
                    async with Client(srv.url) as ci:
                        t0 = time.perf_counter()
                        res = await ci.call_tool("generate_domain",
                                                 {"workspace": ws, "code": "while True:\n    pass\n"})
                        outcomes.append({"is_error": bool(res.is_error), "data": structured(res),
                                         "s": time.perf_counter() - t0})

                async with anyio.create_task_group() as tg:
                    for _ in range(calls):
                        tg.start_soon(one)
                after = await c.call_tool("get_workspace", {"workspace": ws})
                heavy = await c.call_tool("solve", {"domain_pddl": BW_PDDL_DOMAIN, "problem_pddl": BW_PDDL_PROBLEM})
                view = structured(after)
            busy = [o for o in outcomes if o["is_error"] and _is_busy(o["data"])]
            return {
                "calls": calls, "busy": len(busy), "ran": calls - len(busy),
                "busy_error": busy[0]["data"]["error"] if busy else None,
                "busy_answer_s": pct_or_none([o["s"] for o in busy], 0.5),
                "domain_version_after": (view.get("versions") or {}).get("domain"),
                "light_call_ok": not after.is_error,
                "heavy_call_after": (structured(heavy).get("result") or {}).get("status"),
            }

        out = anyio.run(main)
        out["server_alive"] = srv.proc.poll() is None
    return out
