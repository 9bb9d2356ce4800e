"""Two stateless HTTP replicas (`serve --http --stateless`) over one store: no request depends on which
process served the previous one. Real processes on loopback ports; the client's requests are routed
per request (a transport that rewrites the port), like a balancer without affinity would.

* a workspace solved on replica A is read back and solved again on replica B;
* a 2026-07-28 (MRTR) question asked by plan_task on A is answered in a retry that B serves: the
  request state (sealed under the shared TAPAS_HTTP_STATE_KEY) and the suspended conversation (in
  the store) are all B needs. B's scripts hold only the replies after the question: a replica that
  redid A's work would run out of them; a replica under another state key refuses the retry;
* a session-era client gets needs_input on A (no back channel without sessions) and answers on B.
Scripted replies: wiring, not capability. The replicas are started once for the module.

The store is PostgreSQL (a fresh schema) when TAPAS_TEST_PG_URL is set, else one shared TAPAS_HOME
(SQLite)."""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
from pathlib import Path

import httpx2
import pytest
from mcp import Client
from mcp.client.streamable_http import streamable_http_client
from mcp.shared.exceptions import MCPError
from mcp_types import ElicitResult

from tapas_mcp.config import load_settings
from tapas_mcp.llm import tool_reply
from tests.agents.conftest import ok, py
from tests.agents.scenarios import COLOUR_DOMAIN, COLOUR_INIT
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT
from tests.server._replicas import Router, replicas as start_replicas
from tests.server.conftest import data
from tests.server.test_llm_tools import ANSWERS, QUESTIONS
from tests.server.test_stdio_questions import PLAN
from tests.workspaces.conftest import PG_ENV, with_schema

pytestmark = pytest.mark.anyio

BW = Path("/work/shared/benchmarks/llmp/blocksworld")
if not BW.is_dir():  # the repository's copy of the benchmark
    BW = Path(__file__).resolve().parents[2] / "benchmarks" / "llmp" / "blocksworld"

#: replica A: everything plan_task asks of the LLM up to the question (the initial-state generator's ask_user)
SCRIPT_A = {
    "domain_generator": [py(BLOCKSWORLD_DOMAIN), py(COLOUR_DOMAIN)],
    "initial_state_generator": [py(BLOCKSWORLD_INIT), tool_reply("ask_user", questions=QUESTIONS)],
    "goal_generator": [tool_reply("missing_or_incorrect_fluent", fluent_name="color",
                                  fluent_description="the colour of each block")],
    "critic": [ok()] * 5,
}
#: replica B: only what comes after the answers
SCRIPT_B = {
    "initial_state_generator": [py(COLOUR_INIT)],
    "goal_generator": [py("problem.add_goal(on(b3, b1))\n")],
    "critic": [ok()] * 5,
    "intent_checker": ['{"score": 0.95, "violated": [], "feedback": "ok"}'],
}


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="module")
def store_env(tmp_path_factory):
    """TAPAS_HOME shared by the replicas, plus TAPAS_DB_URL on a fresh schema when PostgreSQL is there."""
    env = {"TAPAS_HOME": str(tmp_path_factory.mktemp("replicas") / "home")}
    base = os.environ.get(PG_ENV, "")
    if not base:
        yield env
        return
    import psycopg

    schema = "t_" + secrets.token_hex(6)
    with psycopg.connect(base, autocommit=True) as admin:
        admin.execute(f"CREATE SCHEMA {schema}")
    try:
        yield {**env, "TAPAS_DB_URL": with_schema(base, schema)}
    finally:
        with psycopg.connect(base, autocommit=True) as admin:
            admin.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


@pytest.fixture(scope="module")
def replicas(tmp_path_factory, store_env):
    """Ports of three replicas started together and killed in teardown: ``a`` (the replies before the
    question, for the three tests that ask), ``b`` (those after it, for two of them; same state key)
    and ``c`` (no replies, another state key)."""
    key = secrets.token_hex(32)
    plan = {"a": (SCRIPT_A, 3, {"TAPAS_HTTP_STATE_KEY": key}, []),
            "b": (SCRIPT_B, 2, {"TAPAS_HTTP_STATE_KEY": key}, []),
            "c": ({}, 0, {"TAPAS_HTTP_STATE_KEY": secrets.token_hex(32)}, [])}
    with start_replicas(plan, store_env, tmp_path_factory.mktemp("scripts")) as ports:
        yield ports


def _client(router: Router, port: int, **kw) -> Client:
    http = httpx2.AsyncClient(transport=router, timeout=httpx2.Timeout(30, read=120))
    return Client(streamable_http_client(f"http://127.0.0.1:{port}/mcp", http_client=http), **kw)


async def test_workspace_made_on_one_replica_is_read_and_solved_on_the_other(replicas, store_env):
    a, b = replicas["a"], replicas["b"]
    target = {"port": a}
    router = Router(lambda method, n: target["port"])
    domain, problem = (BW / "domain.pddl").read_text(), (BW / "problems" / "p01.pddl").read_text()
    async with _client(router, a, mode="legacy") as client:  # a session-era client: its session id means nothing to B
        assert client.protocol_version == "2025-11-25"
        first = data(await client.call_tool("solve", {"domain_pddl": domain, "problem_pddl": problem}))
        assert first["result"]["status"] == "solved" and first["result"]["validation"]["valid"] is True, first
        ws = first["workspace"]
        target["port"] = b
        view = data(await client.call_tool("get_workspace", {"workspace": ws}))
        assert view["workspace"] == ws and view["versions"] == first["source_versions"], view
        assert view["last_plan_status"] == "solved", view
        again = data(await client.call_tool("solve", {"workspace": ws}))
        assert again["result"]["status"] == "solved" and again["workspace"] == ws, again
        assert again["result"]["plan"] == first["result"]["plan"] and again["plan_id"] != first["plan_id"]
    calls = [(m, p) for m, p, _ in router.log if m == "tools/call"]
    assert [p for _, p in calls] == [a, b, b], router.log
    sqlite_file = load_settings(env={}, home=store_env["TAPAS_HOME"]).db_path
    assert sqlite_file.exists() is ("TAPAS_DB_URL" not in store_env)  # the store the replicas shared


def test_stateless_without_a_shared_state_key_is_refused(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "serve", "--http", "--stateless", "--port", "1"],
                         env={**env, "TAPAS_HOME": str(tmp_path)}, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "TAPAS_HTTP_STATE_KEY" in out.stderr, out.stderr
    stdio = subprocess.run([sys.executable, "-m", "tapas_mcp", "serve", "--stateless"], stdin=subprocess.DEVNULL,
                           env={**env, "TAPAS_HOME": str(tmp_path)}, capture_output=True, text=True, timeout=60)
    assert stdio.returncode == 2 and "--http" in stdio.stderr, stdio.stderr


async def test_mrtr_question_asked_on_one_replica_is_answered_on_the_other(replicas):
    a, b = replicas["a"], replicas["b"]
    def pick(method: str, n: int) -> int:  # the first tools/call (and anything before it) on A, the rest on B
        if method == "tools/call":
            return a if n == 1 else b
        return a if n == 0 else b

    asked = []

    async def elicit(context, params):
        asked.append(params.message)
        return ElicitResult(action="accept", content=ANSWERS)

    router = Router(pick)
    async with _client(router, a, elicitation_callback=elicit) as client:
        assert client.protocol_version == "2026-07-28"
        out = data(await client.call_tool("plan_task", PLAN))
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out
    assert len(asked) == 1 and "What colour is block b1?" in asked[0]
    assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]  # continued on B, nothing redone
    assert [p for m, p, _ in router.log if m == "tools/call"] == [a, b], router.log


async def test_a_replica_with_another_state_key_refuses_the_retry(replicas):
    """The shared key is what lets B open A's request state: under another key the retry is refused
    (a protocol error naming the request state), and B runs none of the work."""
    a, b = replicas["a"], replicas["c"]
    def pick(method: str, n: int) -> int:
        return a if n <= 1 else b

    async def elicit(context, params):
        return ElicitResult(action="accept", content=ANSWERS)

    async with _client(Router(pick), a, elicitation_callback=elicit) as client:
        with pytest.raises(MCPError, match="requestState"):
            await client.call_tool("plan_task", PLAN)


async def test_legacy_client_gets_needs_input_on_one_replica_and_answers_on_the_other(replicas):
    """Stateless HTTP has no back channel for server-to-client requests, so even a client that
    declares elicitation gets ``needs_input`` (no push elicitation, which needs session affinity);
    its answers with the resume token continue the stored conversation on the other replica."""
    a, b = replicas["a"], replicas["b"]
    target = {"port": a}
    asked = []

    async def elicit(context, params):  # must not be called: there is no channel for it
        asked.append(params.message)
        return ElicitResult(action="accept", content=ANSWERS)

    router = Router(lambda method, n: target["port"])
    async with _client(router, a, mode="legacy", elicitation_callback=elicit) as client:
        first = data(await client.call_tool("plan_task", PLAN))
        assert first["status"] == "needs_input" and [q["id"] for q in first["questions"]] == list(ANSWERS), first
        target["port"] = b
        out = data(await client.call_tool("plan_task", {"workspace": first["workspace"], "answers": ANSWERS,
                                                        "resume": first["resume"]}))
    assert asked == []
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out
    assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]
    assert [p for m, p, _ in router.log if m == "tools/call"] == [a, b], router.log
