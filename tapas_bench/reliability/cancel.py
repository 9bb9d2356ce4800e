"""Cancellation and soak: a cancelled call ends its job (client cancel, client death, raw HTTP), a
queued call is cancelled too, and a long mixed run leaves no process, file or memory behind."""

from __future__ import annotations

import json
import random
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import anyio
from mcp import Client

from tapas_bench.reliability.load import latency_table
from tapas_bench.reliability.server import (
    BW_PDDL_DOMAIN,
    BW_PDDL_PROBLEM,
    RawSession,
    ServerProc,
    bw_domain,
    bw_goal,
    bw_init,
    bw_pddl_problem,
    cmdline,
    descendants,
    raw_request,
    rss_kb,
    server_env,
    structured,
    tree_rss_kb,
    wait_gone,
)


LOOP_CODE = "while True:\n    pass\n"
_LONG = {"TAPAS_SANDBOX_CPU_S": "120", "TAPAS_SANDBOX_WALL_S": "120"}  # only a cancel can end a job early


def _ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rfind(")") + 2:].split()[1])


def job_processes(srv: ServerProc, before: set[int]) -> set[int]:
    """Descendants that appeared since ``before`` and are not direct children of the server
    (a restarted zygote or a world process is a child; sandbox jobs and planners are grandchildren)."""
    return {p for p in descendants(srv.pid) - before if _ppid(p) != srv.pid}


def _wait_jobs(srv: ServerProc, before: set[int], timeout: float = 20.0, want: str | None = None) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = job_processes(srv, before)
        if jobs and (want is None or any(want in cmdline(p) for p in jobs)):
            time.sleep(0.2)
            return job_processes(srv, before)
        time.sleep(0.05)
    return set()


def _hard_solve_args() -> dict:
    return {"domain_pddl": BW_PDDL_DOMAIN, "problem_pddl": bw_pddl_problem(18, seed=3),
            "planner": "fast-downward-opt", "timeout_s": 300}


def _cancel_raw(srv: ServerProc, how: str, tool: str, args: dict, want: str | None) -> dict:
    before = descendants(srv.pid)
    sess = RawSession(srv.port)
    sess.open()
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["reply"] = sess.call("tools/call", {"name": tool, "arguments": args}, timeout=200)
        except Exception as exc:  # noqa: BLE001 - recorded
            box["exc"] = repr(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    jobs = _wait_jobs(srv, before, want=want)
    t0 = time.monotonic()
    if how == "notifications/cancelled":
        sess.notify("notifications/cancelled", {"requestId": sess._id, "reason": "test"})
    else:  # DELETE the session
        raw_request(srv.port, "DELETE", "/mcp", None, sess._hdrs())
    left = wait_gone(jobs, 15)
    gone_s = time.monotonic() - t0
    th.join(30)
    return {"jobs": len(jobs), "left": sorted(left), "gone_s": round(gone_s, 2),
            "reply": str(box.get("reply") or box.get("exc"))[:160]}


def _cancel_client(srv: ServerProc, mode: str, tool: str, args: dict, want: str | None) -> dict:
    async def main() -> dict:
        before = descendants(srv.pid)
        async with Client(srv.url, mode=mode) as c:
            await c.list_tools()
            found: dict[str, Any] = {}

            async def watch(scope: anyio.CancelScope) -> None:
                found["jobs"] = await anyio.to_thread.run_sync(lambda: _wait_jobs(srv, before, want=want))
                scope.cancel()

            with anyio.CancelScope() as scope:
                async with anyio.create_task_group() as tg:
                    tg.start_soon(watch, scope)
                    await c.call_tool(tool, args)
            t0 = time.monotonic()
            left = await anyio.to_thread.run_sync(lambda: wait_gone(found.get("jobs", set()), 15))
            gone_s = time.monotonic() - t0
            alive = bool((await c.list_tools()).tools)  # the same client session still works
        return {"jobs": len(found.get("jobs", ())), "left": sorted(left), "gone_s": round(gone_s, 2),
                "client_alive": alive}

    return anyio.run(main)


def _cancel_by_client_death(srv: ServerProc, tool: str, args: dict, want: str | None) -> dict:
    code = ("import anyio, json, sys\nfrom mcp import Client\n"
            "async def m():\n"
            f"    async with Client({srv.url!r}) as c:\n"
            f"        await c.call_tool({tool!r}, json.loads(sys.argv[1]))\n"
            "anyio.run(m)\n")
    before = descendants(srv.pid)
    proc = subprocess.Popen([sys.executable, "-c", code, json.dumps(args)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=server_env(srv.home))
    try:
        jobs = _wait_jobs(srv, before, want=want)
    finally:
        proc.kill()
        proc.wait(30)
    t0 = time.monotonic()
    left = wait_gone(jobs, 15)
    return {"jobs": len(jobs), "left": sorted(left), "gone_s": round(time.monotonic() - t0, 2)}


def run_cancel(workdir: Path, *, cases: list[str] | None = None) -> dict:
    """A call that starts a sandbox job (an endless loop) or a planner (optimal search on a hard
    problem) is cancelled in every way a client can: its jobs must be gone promptly, far inside the
    120 s limits the server was given."""
    rows: list[dict] = []
    with ServerProc(Path(workdir) / "home", env_extra=_LONG) as srv:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        loop = ("generate_domain", {"workspace": ws, "code": LOOP_CODE}, None)
        plan = ("solve", _hard_solve_args(), "downward")
        table = {
            "sandbox/notifications-cancelled": lambda: _cancel_raw(srv, "notifications/cancelled", *loop),
            "sandbox/session-delete": lambda: _cancel_raw(srv, "delete", *loop),
            "sandbox/client-cancel-2026": lambda: _cancel_client(srv, "auto", *loop),
            "sandbox/client-cancel-legacy": lambda: _cancel_client(srv, "legacy", *loop),
            "sandbox/client-killed": lambda: _cancel_by_client_death(srv, *loop),
            "planner/notifications-cancelled": lambda: _cancel_raw(srv, "notifications/cancelled", *plan),
            "planner/client-cancel-2026": lambda: _cancel_client(srv, "auto", *plan),
            "planner/client-killed": lambda: _cancel_by_client_death(srv, *plan),
        }
        for name in cases or list(table):
            row = {"case": name, **table[name]()}
            row["ok"] = row["jobs"] > 0 and not row["left"]
            rows.append(row)
        after = structured(s.tool("get_workspace", {"workspace": ws}))
        version = (after.get("versions") or {}).get("domain")
        alive = srv.proc.poll() is None
    return {"cases": len(rows), "stopped": sum(r["ok"] for r in rows), "rows": rows,
            "domain_version_after": version, "server_alive": alive}


def _files(root: Path) -> set[str]:
    out: set[str] = set()
    if root.is_dir():
        for p in root.rglob("*"):
            out.add(str(p.relative_to(root)) + ("/" if p.is_dir() else ""))
    return out


_DB_FILES = re.compile(r"^workspaces\.sqlite3(-wal|-shm|-journal)?$")


def run_soak(workdir: Path, *, duration_s: float = 60.0, clients: int = 3, seed: int = 5) -> dict:
    """Mixed calls from ``clients`` concurrent MCP clients for ``duration_s``: full pipelines, PDDL
    solves, plan validation, reads, bad input, cancelled sandbox and planner calls. Before and after
    (once idle): server RSS, process tree, files in the home and in the server's TMPDIR."""
    workdir = Path(workdir)
    tmp = workdir / "tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    env = {**_LONG, "TMPDIR": str(tmp), "TAPAS_MAX_CONCURRENCY": "6"}
    counts: dict[str, int] = {}
    latency: dict[str, list[float]] = {}
    unexpected: list[str] = []
    rss_samples: list[int] = []
    srv = ServerProc(workdir / "home", env_extra=env)
    srv.start()
    try:

        async def pipeline(c: Any, tag: str) -> str:
            ws = structured(await c.call_tool("generate_domain", {"code": bw_domain()}))["workspace"]
            await c.call_tool("generate_initial_state", {"workspace": ws, "code": bw_init(tag)})
            await c.call_tool("generate_goal", {"workspace": ws, "code": bw_goal(tag)})
            res = structured(await c.call_tool("solve", {"workspace": ws}))
            if (res.get("result") or {}).get("status") != "solved":
                unexpected.append(f"pipeline {tag}: {str(res)[:200]}")
            return ws

        async def cancelled(c: Any, tool: str, args: dict, after: float) -> None:
            with anyio.move_on_after(after):
                await c.call_tool(tool, args)

        async def one_op(c: Any, rng: random.Random, op: str, i: int, tag: str, state: dict) -> None:
            if op == "pipeline":
                state["ws"] = await pipeline(c, f"{tag}i{i}")
                return
            ws = state.get("ws")
            if op == "solve_pddl":
                res = await c.call_tool("solve", {"domain_pddl": BW_PDDL_DOMAIN, "problem_pddl": BW_PDDL_PROBLEM})
            elif op == "validate":
                res = await c.call_tool("validate_plan", {"workspace": ws, "plan": "(pickup x)\n"})
            elif op == "read":
                await c.read_resource(f"tapas://workspaces/{ws}/history")
                await c.read_resource(f"tapas://workspaces/{ws}/plan")
                res = await c.call_tool("get_workspace", {"workspace": ws})
            elif op == "bad_input":
                res = await c.call_tool("solve", {"workspace": ws, "planner": "nope", "bogus": 1})
                if not res.is_error:
                    unexpected.append("bad input accepted")
                res = await c.call_tool("get_workspace", {"workspace": "ws-" + "z" * 16})
                if not res.is_error:
                    unexpected.append("unknown workspace accepted")
                return
            elif op == "bad_code":
                res = await c.call_tool("generate_domain", {"code": "import os\nos.system('id')\n"})
                if structured(res).get("accepted"):
                    unexpected.append("hostile code accepted")
                return
            elif op == "cancel_sandbox":
                await cancelled(c, "generate_domain", {"workspace": ws, "code": LOOP_CODE}, rng.uniform(0.2, 1.0))
                return
            elif op == "cancel_planner":
                await cancelled(c, "solve", _hard_solve_args(), rng.uniform(0.5, 2.0))
                return
            else:  # pragma: no cover
                raise ValueError(op)
            data = structured(res)
            if res.is_error and (data.get("error") or {}).get("code") in ("internal_error", None):
                unexpected.append(f"{op}: {str(data)[:200]}")

        ops = ["pipeline", "solve_pddl", "validate", "read", "bad_input", "bad_code", "cancel_sandbox", "read",
               "cancel_planner", "validate"]

        async def client_loop(k: int, until: float) -> None:
            rng = random.Random(seed * 100 + k)
            state: dict[str, Any] = {}
            async with Client(srv.url) as c:
                state["ws"] = await pipeline(c, f"s{k}w")
                i = 0
                while time.monotonic() < until:
                    op = ops[i % len(ops)] if i < len(ops) else rng.choice(ops)
                    t_op = time.perf_counter()
                    try:
                        await one_op(c, rng, op, i, f"s{k}", state)
                    except Exception as exc:  # noqa: BLE001 - a transport error is a finding
                        unexpected.append(f"{op}: {exc!r}")
                    latency.setdefault(op, []).append(time.perf_counter() - t_op)
                    counts[op] = counts.get(op, 0) + 1
                    i += 1

        async def sampler(until: float) -> None:
            while time.monotonic() < until:
                rss_samples.append(rss_kb(srv.pid))
                await anyio.sleep(2.0)

        async def warm() -> None:
            async with Client(srv.url) as c:
                await c.call_tool("reset_world", {"world": "tabletop"})  # SIGTERM at the end must take it down
                await pipeline(c, "warm")
                await c.call_tool("solve", {"domain_pddl": BW_PDDL_DOMAIN, "problem_pddl": BW_PDDL_PROBLEM})

        anyio.run(warm)
        time.sleep(1.0)
        base = {"rss_kb": rss_kb(srv.pid), "tree_rss_kb": tree_rss_kb(srv.pid),
                "procs": descendants(srv.pid), "tmp": _files(tmp), "home": _files(srv.home)}

        async def main() -> None:
            until = time.monotonic() + duration_s
            async with anyio.create_task_group() as tg:
                tg.start_soon(sampler, until)
                for k in range(clients):
                    tg.start_soon(client_loop, k, until)

        t0 = time.perf_counter()
        anyio.run(main)
        wall = time.perf_counter() - t0
        # idle: every job of a finished or cancelled call must be gone
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and job_processes(srv, base["procs"]):
            time.sleep(0.2)
        leaked_jobs = sorted(job_processes(srv, base["procs"]))
        end = {"rss_kb": rss_kb(srv.pid), "tree_rss_kb": tree_rss_kb(srv.pid), "procs": descendants(srv.pid),
               "tmp": _files(tmp), "home": _files(srv.home)}
        alive = srv.proc.poll() is None
        family = descendants(srv.pid)
    finally:
        rc = srv.stop()
    after_stop = sorted(wait_gone(family, 20))
    new_home = sorted(f for f in end["home"] - base["home"] if not _DB_FILES.match(f))
    return {
        "duration_s": round(wall, 1), "clients": clients, "calls": sum(counts.values()), "ops": counts,
        "latency": latency_table(latency),
        "unexpected": unexpected[:20], "unexpected_count": len(unexpected), "server_alive": alive,
        "rss_start_mb": round(base["rss_kb"] / 1024, 1), "rss_end_mb": round(end["rss_kb"] / 1024, 1),
        "rss_max_mb": round(max(rss_samples or [0]) / 1024, 1),
        "rss_growth_mb": round((end["rss_kb"] - base["rss_kb"]) / 1024, 1),
        "tree_rss_start_mb": round(base["tree_rss_kb"] / 1024, 1), "tree_rss_end_mb": round(end["tree_rss_kb"] / 1024, 1),
        "procs_start": len(base["procs"]), "procs_end": len(end["procs"]), "leaked_jobs": leaked_jobs,
        "tmp_files_start": len(base["tmp"]), "tmp_files_end": len(end["tmp"]),
        "tmp_leaked": sorted(end["tmp"] - base["tmp"])[:20], "home_new_files": new_home[:20],
        "stop_rc": rc, "procs_after_stop": after_stop,
    }


def run_cancel_queued(workdir: Path) -> dict:
    """One sandbox worker: call A runs an endless loop, call B waits for the worker and is cancelled
    while it waits, then A is cancelled. B's job must not run on once the worker frees up (its cancel
    reaches the zygote right behind the job), and a normal call afterwards must not wait for it."""
    with ServerProc(Path(workdir) / "home", env_extra={**_LONG, "TAPAS_SANDBOX_WORKERS": "1"}) as srv:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        before = descendants(srv.pid)
        sessions = [RawSession(srv.port), RawSession(srv.port)]
        threads = []
        for sess in sessions:
            sess.open()
            th = threading.Thread(target=lambda sess=sess: sess.call(
                "tools/call", {"name": "generate_domain", "arguments": {"workspace": ws, "code": LOOP_CODE}},
                timeout=200), daemon=True)
            threads.append(th)
        threads[0].start()
        first = _wait_jobs(srv, before)
        threads[1].start()
        time.sleep(1.0)  # B is now waiting for the only worker
        sessions[1].notify("notifications/cancelled", {"requestId": sessions[1]._id, "reason": "queued"})
        time.sleep(0.5)
        sessions[0].notify("notifications/cancelled", {"requestId": sessions[0]._id, "reason": "running"})
        gone_first = not wait_gone(first, 15)
        time.sleep(2.0)
        lingering = sorted(job_processes(srv, before))
        t0 = time.perf_counter()
        res = s.tool("generate_domain", {"workspace": ws, "code": bw_domain() + "\n# after the cancels\n"},
                     timeout=200)
        next_call_s = time.perf_counter() - t0
        for th in threads:
            th.join(5)
        return {"first_job_gone": gone_first, "lingering_jobs": lingering, "next_call_s": round(next_call_s, 2),
                "next_call_ok": bool(structured(res).get("accepted"))}
