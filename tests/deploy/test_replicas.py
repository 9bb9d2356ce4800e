"""The team deployment, for real: ``deploy/local.sh up`` starts PostgreSQL, a Chroma server, two
stateless replicas and HAProxy (once for the module; ``down`` in teardown), and MCP clients with
the bearer token talk to it as a team's would.

* a workspace made on replica 1 is solved on replica 2 (direct URLs); memory stored on one is
  recalled on the other (the Chroma server);
* 20 clients through the balancer create, solve and read back their own workspaces: all succeed,
  both replicas served them, nobody sees another's problem; 6 clients append to one shared
  workspace with optimistic concurrency and retries: every append is there (no lost update);
* one workspace written from both replicas at once: exactly one commit wins, the other gets a
  structured ``conflict``;
* the two replicas started together against an empty PostgreSQL ran the migrations once;
* last (it kills replica 1): two questions from ``plan_task`` (scripted LLM) are pending from
  replica 1 (a session-era client's ``needs_input``, a 2026-07-28 client's input-required result
  whose answer waits) and a slow ``solve`` runs on it when ``kill-replica 1`` hits; the client
  retries the solve through the balancer (replica 2 solves it; no half-written version, no plan from
  the dead call), the balancer keeps answering, and both conversations resume on replica 2.

Without haproxy or PostgreSQL (and not root to install them) the module is skipped with the
reason, except under CI (``CI`` set), where a deployment that cannot start fails. Scripted LLM
replies are wiring, not capability."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from mcp_types import ElicitResult

from tapas_bench.replicas import Deployment, client, data
from tapas_mcp.workspaces.store import SCHEMA_VERSION
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_GOAL, BLOCKSWORLD_INIT
from tests.server._replicas import Router
from tests.server.test_http_stateless import BW, SCRIPT_A, SCRIPT_B
from tests.server.test_llm_tools import ANSWERS
from tests.server.test_stdio_questions import PLAN

pytestmark = [pytest.mark.anyio, pytest.mark.timeout(400)]

TERMES = BW.parent / "termes"  # LLM+P termes: p05 takes Fast Downward ~10 s


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _can_have(binary: str, probe: bool) -> bool:
    return probe or shutil.which(binary) is not None or os.geteuid() == 0


def _skip_reason() -> str | None:
    have_pg = any(Path("/usr/lib/postgresql").glob("*/bin/initdb")) or shutil.which("initdb") is not None
    missing = [name for name, have in (("haproxy", _can_have("haproxy", False)),
                                       ("postgresql", _can_have("initdb", have_pg))) if not have]
    try:
        import psycopg  # noqa: F401
    except ImportError:
        missing.append("psycopg (the postgres extra)")
    if missing:
        return f"the replica tests need {', '.join(missing)}: not installed, and not root to apt-get install them"
    return None


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    reason = _skip_reason()
    if reason and not os.environ.get("CI"):
        pytest.skip(reason)
    env = {"TAPAS_LLM_PROVIDER": "scripted", "TAPAS_LLM_MODEL": "scripted", "TAPAS_SANDBOX_WORKERS": "2",
           "TAPAS_MAX_CONCURRENCY": "16",  # 20 clients on 2 replicas: no `busy` refusals
           "TAPAS_LOG": "info"}
    scripts = tmp_path_factory.mktemp("scripts")
    for n, script in ((1, SCRIPT_A), (2, SCRIPT_B)):  # replica 1: up to the question; 2: after it
        lines = []
        for agent, replies in script.items():
            path = scripts / f"{n}-{agent}.json"
            path.write_text(json.dumps(replies * 2))  # the legacy and the 2026-07-28 conversation
            lines.append(f"TAPAS_LLM_{agent.upper()}_SCRIPT={path}")
        (scripts / f"replica-{n}.env").write_text("\n".join(lines) + "\n")
        env[f"TAPAS_DEPLOY_ENV_{n}"] = str(scripts / f"replica-{n}.env")
    try:
        dep = Deployment.up(env)
    except RuntimeError as exc:
        pytest.fail(str(exc), pytrace=False)
    try:
        yield dep
    finally:
        out = dep.down()
        assert out.returncode == 0, out.stderr
        assert not dep.run_dir.exists()


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1].split("/")[0])


async def _ok(res) -> dict:
    assert not res.is_error, data(res)
    return data(res)


def _problem(path: Path) -> tuple[str, str]:
    return (path.parent.parent / "domain.pddl").read_text(), path.read_text()


async def test_a_workspace_made_on_replica_1_is_solved_on_replica_2(deployment):
    r1, r2 = deployment.replicas
    domain, problem = _problem(BW / "problems" / "p03.pddl")
    async with client(r1, deployment.token) as c1:
        made = await _ok(await c1.call_tool("load_pddl", {"domain_pddl": domain, "problem_pddl": problem}))
        stored = await _ok(await c1.call_tool("store_memory", {"summary": "in blocksworld, clear the top block first"}))
    async with client(r2, deployment.token) as c2:
        out = await _ok(await c2.call_tool("solve", {"workspace": made["workspace"]}))
        assert out["result"]["status"] == "solved" and out["result"]["validation"]["valid"] is True, out
        view = await _ok(await c2.call_tool("get_workspace", {"workspace": made["workspace"]}))
        assert view["last_plan_status"] == "solved" and view["versions"] == {"domain_pddl": 1, "problem_pddl": 1}
        recalled = await _ok(await c2.call_tool("recall_memory", {"query": "blocksworld: which block to clear first"}))
    assert stored["id"] in [m["entry"]["id"] for m in recalled["memories"]], recalled  # one Chroma server behind both


async def test_twenty_clients_through_the_balancer(deployment):
    """Own workspaces: all succeed, no crossings. One shared workspace: every append survives."""
    problems = sorted((BW / "problems").glob("p*.pddl"))[:20]
    domain = (BW / "domain.pddl").read_text()

    async def one(i: int) -> dict:
        text = problems[i].read_text()
        async with client(deployment.balancer, deployment.token) as c:
            made = await _ok(await c.call_tool("load_pddl", {"domain_pddl": domain, "problem_pddl": text,
                                                            "title": f"client {i}"}))
            solved = await _ok(await c.call_tool("solve", {"workspace": made["workspace"]}))
            view = await _ok(await c.call_tool("get_workspace", {"workspace": made["workspace"]}))
            back = (await c.read_resource(f"tapas://workspaces/{made['workspace']}/problem.pddl")).contents[0].text
        return {"i": i, "ws": made["workspace"], "solved": solved, "view": view, "back": back, "text": text}

    t0 = time.monotonic()
    results = await asyncio.gather(*(one(i) for i in range(20)))
    elapsed = time.monotonic() - t0
    assert len({r["ws"] for r in results}) == 20
    for r in results:
        assert r["solved"]["result"]["status"] == "solved" and r["solved"]["result"]["validation"]["valid"], r["i"]
        assert r["view"]["title"] == f"client {r['i']}" and r["view"]["last_plan_status"] == "solved"
        assert r["back"].strip() == r["text"].strip(), f"client {r['i']} read back another problem"
    # both replicas served these clients (the balancer's counters per server)
    import httpx2

    rows = [line.split(",") for line in httpx2.get(deployment.status + ";csv", timeout=10).text.splitlines()
            if line.startswith("tapas,127.")]
    served = {row[1]: int(row[7]) for row in rows}  # stot: sessions (requests) per server
    assert len(served) == 2 and all(n >= 20 for n in served.values()), served
    print(f"20 clients: {elapsed:.1f} s; requests per replica {served}")

    # no lost update: 6 writers append a goal to one workspace, each retrying on conflict
    async with client(deployment.balancer, deployment.token) as c:
        base = await _ok(await c.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN}))
        ws = base["workspace"]
        await _ok(await c.call_tool("generate_initial_state", {"workspace": ws, "code": BLOCKSWORLD_INIT}))
        await _ok(await c.call_tool("generate_goal", {"workspace": ws, "code": BLOCKSWORLD_GOAL}))

    async def writer(k: int) -> int:
        attempts = 0
        async with client(deployment.balancer, deployment.token) as c:
            while True:
                attempts += 1
                view = await _ok(await c.call_tool("get_workspace", {"workspace": ws}))
                res = await c.call_tool("generate_goal", {
                    "workspace": ws, "code": BLOCKSWORLD_GOAL + f"# writer {k}\n",
                    "reason": f"writer {k}", "base_version": view["versions"]["goal"]})
                if res.is_error:
                    assert data(res)["error"]["code"] == "conflict", data(res)
                    continue
                assert data(res)["accepted"] is True, data(res)
                return attempts

    attempts = await asyncio.gather(*(writer(k) for k in range(6)))
    async with client(deployment.balancer, deployment.token) as c:
        view = await _ok(await c.call_tool("get_workspace", {"workspace": ws}))
        history = (await c.read_resource(f"tapas://workspaces/{ws}/history")).contents[0].text
    assert view["versions"]["goal"] == 1 + 6, (view, attempts)  # each writer's version, none overwritten
    assert all(f"writer {k}" in history for k in range(6)), history


async def test_one_workspace_written_from_both_replicas_at_once(deployment):
    r1, r2 = deployment.replicas
    async with client(r1, deployment.token) as c1, client(r2, deployment.token) as c2:
        ws = (await _ok(await c1.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN})))["workspace"]
        edits = [BLOCKSWORLD_DOMAIN + f"\n# edit {k}\n" for k in (1, 2)]
        both = await asyncio.gather(*(c.call_tool("generate_domain", {"workspace": ws, "code": code, "base_version": 1,
                                                                      "reason": f"edit from replica {k}"})
                                      for k, (c, code) in enumerate(zip((c1, c2), edits), 1)))
        view = await _ok(await c2.call_tool("get_workspace", {"workspace": ws}))
        code = (await c1.read_resource(f"tapas://workspaces/{ws}/domain.py")).contents[0].text
    won = [r for r in both if not r.is_error]
    lost = [r for r in both if r.is_error]
    assert len(won) == 1 and len(lost) == 1, [data(r) for r in both]
    assert data(won[0])["accepted"] is True and data(won[0])["version"] == 2
    assert data(lost[0])["error"]["code"] == "conflict", data(lost[0])
    assert view["versions"]["domain"] == 2
    assert code == edits[both.index(won[0])]  # the winner's text, whole


def test_two_replicas_started_together_ran_the_migrations_once(deployment):
    import psycopg

    with psycopg.connect(deployment.db_url, connect_timeout=10) as conn:
        rows = conn.execute("SELECT version FROM schema_version").fetchall()
    assert rows == [(SCHEMA_VERSION,)]
    logs = [(deployment.run_dir / f"replica-{n}.log").read_text() for n in (1, 2)]
    done = [line for log in logs for line in log.splitlines() if "migrated to schema" in line]
    assert len(done) == SCHEMA_VERSION, done  # each migration once, by one of the two
    assert sum("migrated to schema" in log for log in logs) == 1  # and all by the same replica


async def test_kill_replica_1_during_solve_and_a_pending_question(deployment):
    r1, r2 = deployment.replicas
    if not TERMES.is_dir():
        pytest.skip(f"the slow problem (LLM+P termes) is not at {TERMES}")
    domain, problem = _problem(TERMES / "problems" / "p05.pddl")  # Fast Downward: ~10 s here
    port = {"r1": _port(r1), "balancer": _port(deployment.balancer)}
    async with client(r1, deployment.token, mode="legacy") as c1:
        # a session-era client: needs_input with a resume token (the conversation is in the store)
        asked = await _ok(await c1.call_tool("plan_task", PLAN))
        assert asked["status"] == "needs_input" and [q["id"] for q in asked["questions"]] == list(ANSWERS), asked
        # a 2026-07-28 client: the question as an input-required result, answered after the kill; its
        # first call goes to replica 1, its retry with the answers to the balancer
        questions, answer = [], asyncio.Event()

        async def elicit(context, params):
            questions.append(params.message)
            await answer.wait()
            return ElicitResult(action="accept", content=ANSWERS)

        def pick(method: str, n: int) -> int:
            return port["r1"] if n <= 1 else port["balancer"]

        router = Router(pick)

        async def modern() -> dict:
            async with client(r1, deployment.token, transport=router, elicitation_callback=elicit) as c:
                assert c.protocol_version == "2026-07-28"
                return await _ok(await c.call_tool("plan_task", PLAN))

        mrtr = asyncio.create_task(modern())
        for _ in range(300):
            if questions or mrtr.done():
                break
            await asyncio.sleep(0.1)
        assert questions and "What colour is block b1?" in questions[0], (questions, mrtr)
        made = await _ok(await c1.call_tool("load_pddl", {"domain_pddl": domain, "problem_pddl": problem}))
        ws = made["workspace"]
        running = asyncio.create_task(c1.call_tool("solve", {"workspace": ws}))
        await asyncio.sleep(3.0)
        assert not running.done(), "the solve finished before the kill: pick a slower problem"
        pid = deployment.pid("replica-1")
        await asyncio.to_thread(deployment.kill_replica, 1)
        with pytest.raises(Exception):  # noqa: B017 - the transport's error, whatever its type
            await running
    answer.set()
    resumed = await mrtr
    assert resumed["status"] == "solved" and resumed["solve"]["validation"]["valid"] is True, resumed
    assert [s["stage"] for s in resumed["stages"]] == ["initial_state", "goal"]  # continued on replica 2
    assert [p for m, p, _ in router.log if m == "tools/call"] == [port["r1"], port["balancer"]], router.log
    assert not Path(f"/proc/{pid}").exists()
    assert (deployment.run_dir / "replica-1.killed").exists()  # down will not signal a reusable pid
    deployment.kill_replica(1)  # again: nothing to do, not an error
    async with client(deployment.balancer, deployment.token) as c:
        again = await _ok(await c.call_tool("solve", {"workspace": ws}))  # the client's retry
        assert again["result"]["status"] == "solved" and again["result"]["validation"]["valid"] is True, again
        for _ in range(6):  # round-robin would pick replica 1 every other call: all answer
            view = await _ok(await c.call_tool("get_workspace", {"workspace": ws}))
            assert view["versions"] == {"domain_pddl": 1, "problem_pddl": 1} and view["last_plan_status"] == "solved"
    import psycopg

    with psycopg.connect(deployment.db_url, connect_timeout=10) as conn:
        plans = conn.execute("SELECT status FROM plans WHERE workspace_id = %s", (ws,)).fetchall()
        artifacts = conn.execute("SELECT kind, version FROM artifacts WHERE workspace_id = %s ORDER BY kind",
                                 (ws,)).fetchall()
    assert plans == [("solved",)]  # the killed call left no plan, the retry one
    assert artifacts == [("domain_pddl", 1), ("problem_pddl", 1)]
    assert deployment.backend_status()[r1.split("//")[1].split("/")[0]] != "UP"

    async with client(deployment.balancer, deployment.token, mode="legacy") as c:
        out = await _ok(await c.call_tool("plan_task", {"workspace": asked["workspace"], "answers": ANSWERS,
                                                        "resume": asked["resume"]}))
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out
    assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]  # continued on replica 2, nothing redone
    # nothing of the killed replica lingers (its sandbox zygotes exit on their own once it is gone)
    deadline = time.monotonic() + 20
    while any(f"--port {port['r1']}" in line for line in
              subprocess.run(["ps", "-eo", "args="], capture_output=True, text=True).stdout.splitlines()):
        assert time.monotonic() < deadline, "replica 1 still runs after kill-replica"
        time.sleep(0.2)
