"""Per-client tokens mapped to owners, across two stateless replicas over one store (PostgreSQL when
TAPAS_TEST_PG_URL is set, else one shared SQLite home), plus a third replica in today's single-token
mode. Real processes on loopback ports; each request is routed per request (as a balancer without
affinity would), with the token the test chooses.

* alice's workspace is invisible to bob on both replicas (get, solve, delete, resources): her id
  answers him exactly as an unknown id; her workspace is unchanged afterwards;
* bob cannot resume alice's question: neither her MRTR request state (refused on the replica he
  reaches) nor her resume token (her workspace is not found for him); alice resumes it on the other
  replica afterwards;
* the single shared token still works (the default owner's workspaces), and an unknown token is 401;
* with MCP sessions (not stateless) each request is its own token's owner, on any session.
Scripted replies: wiring, not capability.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys

import httpx2
import pytest
from mcp import Client
from mcp.client.streamable_http import streamable_http_client
from mcp.shared.exceptions import MCPError
from mcp_types import ElicitResult

from tests.server.conftest import data
from tests.server._replicas import Router, replicas as start_replicas
from tests.server.test_http_stateless import BW, SCRIPT_A, SCRIPT_B, store_env  # noqa: F401 - a fixture
from tests.server.test_llm_tools import ANSWERS
from tests.server.test_stdio_questions import PLAN

pytestmark = pytest.mark.anyio

TOKENS = {"alice": secrets.token_urlsafe(32), "bob": secrets.token_urlsafe(32)}
SHARED = secrets.token_urlsafe(32)
UNKNOWN_WS = "ws-aaaaaaaaaaaaaaaa"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="module")
def replicas(tmp_path_factory, store_env):  # noqa: F811
    """``a`` and ``b``: stateless replicas with the tokens file of alice and bob and one state key
    (``a`` holds the replies up to the question for two plan_task runs, ``b`` those after it for
    one); ``c``: the single shared token (the default owner), the same store."""
    tmp = tmp_path_factory.mktemp("owners")
    tokens_file = tmp / "tokens.txt"
    tokens_file.write_text("# owner token\n" + "".join(f"{o} {t}\n" for o, t in TOKENS.items()))
    key = {"TAPAS_HTTP_STATE_KEY": secrets.token_hex(32)}
    plan = {"a": (SCRIPT_A, 2, key, ["--tokens", str(tokens_file)]),
            "b": (SCRIPT_B, 1, {**key, "TAPAS_HTTP_TOKENS": str(tokens_file)}, []),
            "c": ({}, 0, {**key, "TAPAS_HTTP_TOKEN": SHARED}, [])}
    with start_replicas(plan, store_env, tmp) as ports:
        yield ports


def _client(pick, **kw) -> tuple[Client, Router]:
    router = Router(pick)
    http = httpx2.AsyncClient(transport=router, timeout=httpx2.Timeout(30, read=120))
    return Client(streamable_http_client("http://127.0.0.1:1/mcp", http_client=http), **kw), router


def _as(port: int, token: str):
    return lambda method, n: (port, token)


def _error(result) -> dict:
    assert result.is_error, result
    return json.loads(result.content[0].text)["error"]


async def _read(client: Client, uri: str) -> str:
    return (await client.read_resource(uri)).contents[0].text


async def test_another_owners_workspace_answers_like_an_unknown_one_on_both_replicas(replicas):
    a, b = replicas["a"], replicas["b"]
    domain, problem = (BW / "domain.pddl").read_text(), (BW / "problems" / "p01.pddl").read_text()
    client, _ = _client(_as(a, TOKENS["alice"]))
    async with client:
        made = data(await client.call_tool("solve", {"domain_pddl": domain, "problem_pddl": problem}))
        ws = made["workspace"]
        assert made["result"]["status"] == "solved"
        assert ws in await _read(client, "tapas://workspaces")
    for port in (a, b):
        client, _ = _client(_as(port, TOKENS["bob"]))
        async with client:
            for tool, args in (("get_workspace", {}), ("solve", {}), ("delete_workspace", {}),
                               ("generate_goal", {"code": "problem.add_goal(on(b1, b2))\n"})):
                theirs = _error(await client.call_tool(tool, {"workspace": ws, **args}))
                unknown = _error(await client.call_tool(tool, {"workspace": UNKNOWN_WS, **args}))
                assert theirs["code"] == "not_found", theirs
                assert json.dumps(theirs).replace(ws, "<ws>") == json.dumps(unknown).replace(UNKNOWN_WS, "<ws>")
            assert json.loads(await _read(client, "tapas://workspaces")) == []
            for name in ("plan", "domain.pddl", "history"):
                with pytest.raises(MCPError) as theirs:
                    await _read(client, f"tapas://workspaces/{ws}/{name}")
                with pytest.raises(MCPError) as unknown:
                    await _read(client, f"tapas://workspaces/{UNKNOWN_WS}/{name}")
                assert str(theirs.value).replace(ws, "<ws>") == str(unknown.value).replace(UNKNOWN_WS, "<ws>")
    # nothing of alice's was touched, on either replica
    client, _ = _client(_as(b, TOKENS["alice"]))
    async with client:
        view = data(await client.call_tool("get_workspace", {"workspace": ws}))
        assert view["last_plan_status"] == "solved" and view["versions"] == made["source_versions"], view
        assert (await _read(client, f"tapas://workspaces/{ws}/plan")).startswith("; status: solved")
        assert [w["id"] for w in json.loads(await _read(client, "tapas://workspaces"))] == [ws]


async def test_bob_cannot_resume_alices_question_and_alice_can(replicas):
    a, b = replicas["a"], replicas["b"]

    async def elicit(context, params):
        return ElicitResult(action="accept", content=ANSWERS)

    # MRTR: alice's question is asked on A; the retry carrying her sealed request state is bob's, on B
    client, router = _client(lambda method, n: (a, TOKENS["alice"]) if n <= 1 else (b, TOKENS["bob"]),
                             elicitation_callback=elicit)
    async with client:
        assert client.protocol_version == "2026-07-28"
        with pytest.raises(MCPError, match="requestState") as exc:
            await client.call_tool("plan_task", PLAN)
        assert "alice" not in str(exc.value) and "ws-" not in str(exc.value)
    assert [(p, t) for m, p, t in router.log if m == "tools/call"] == [(a, TOKENS["alice"]), (b, TOKENS["bob"])]

    # the resume token of a session-era client: alice's workspace does not exist for bob
    client, _ = _client(_as(a, TOKENS["alice"]), mode="legacy")
    async with client:
        first = data(await client.call_tool("plan_task", PLAN))
    assert first["status"] == "needs_input", first
    again = {"workspace": first["workspace"], "answers": ANSWERS, "resume": first["resume"]}
    client, _ = _client(_as(b, TOKENS["bob"]), mode="legacy")
    async with client:
        refused = _error(await client.call_tool("plan_task", again))
    assert refused["code"] == "not_found" and first["resume"] not in json.dumps(refused), refused
    client, _ = _client(_as(b, TOKENS["alice"]), mode="legacy")
    async with client:  # her conversation was not touched: she resumes it on the other replica
        out = data(await client.call_tool("plan_task", again))
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out


async def test_the_single_shared_token_is_the_default_owner_and_unknown_tokens_are_refused(replicas):
    a, c = replicas["a"], replicas["c"]
    domain, problem = (BW / "domain.pddl").read_text(), (BW / "problems" / "p01.pddl").read_text()
    client, _ = _client(_as(c, SHARED))
    async with client:
        mine = data(await client.call_tool("solve", {"domain_pddl": domain, "problem_pddl": problem}))["workspace"]
        assert [w["id"] for w in json.loads(await _read(client, "tapas://workspaces"))] == [mine]
        assert data(await client.call_tool("get_workspace", {"workspace": mine}))["workspace"] == mine
    client, _ = _client(_as(a, TOKENS["alice"]))
    async with client:
        assert _error(await client.call_tool("get_workspace", {"workspace": mine}))["code"] == "not_found"
    for port, token in ((a, SHARED), (c, TOKENS["alice"]), (a, "x" * 43)):
        async with httpx2.AsyncClient() as http:
            r = await http.post(f"http://127.0.0.1:{port}/mcp", json={"jsonrpc": "2.0", "id": 1, "method": "ping"},
                                headers={"authorization": f"Bearer {token}", "accept": "application/json, text/event-stream"})
        assert r.status_code == 401 and token not in r.text, (port, r.status_code)


def test_a_bad_tokens_file_is_refused_naming_the_line_and_never_the_token(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    short = "s" * 20
    bad = tmp_path / "tokens.txt"
    bad.write_text(f"alice {TOKENS['alice']}\n\nbob {short}\n")
    out = subprocess.run([sys.executable, "-m", "tapas_mcp", "serve", "--http", "--port", "1", "--tokens", str(bad)],
                         env={**env, "TAPAS_HOME": str(tmp_path)}, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "line 3" in out.stderr and "32 bytes" in out.stderr, out.stderr
    assert short not in out.stderr and TOKENS["alice"] not in out.stderr


async def test_owners_hold_on_a_session_server_too(tmp_path):
    """``serve --http`` with sessions (not stateless): each request is its token's owner, even on a
    session another owner opened (the session id is no credential)."""
    tokens_file = tmp_path / "tokens.json"
    tokens_file.write_text(json.dumps(TOKENS))
    env = {"TAPAS_HOME": str(tmp_path / "home"), "TAPAS_HTTP_TOKENS": str(tokens_file)}
    with start_replicas({"s": ({}, 0, {}, [])}, env, tmp_path, stateless=False) as ports:
        port = ports["s"]
        who = {"token": TOKENS["alice"]}
        client, _ = _client(lambda method, n: (port, who["token"]), mode="legacy")
        async with client:
            domain, problem = (BW / "domain.pddl").read_text(), (BW / "problems" / "p01.pddl").read_text()
            ws = data(await client.call_tool("load_pddl", {"domain_pddl": domain, "problem_pddl": problem}))["workspace"]
            who["token"] = TOKENS["bob"]  # the same session, bob's token
            assert _error(await client.call_tool("get_workspace", {"workspace": ws}))["code"] == "not_found"
            assert json.loads(await _read(client, "tapas://workspaces")) == []
            who["token"] = TOKENS["alice"]
            assert data(await client.call_tool("get_workspace", {"workspace": ws}))["workspace"] == ws
