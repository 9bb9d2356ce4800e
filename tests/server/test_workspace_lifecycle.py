"""The workspace lifecycle on the MCP surface: in-process through a real client (annotations, the
rejected first submission, listings after a delete), over stdio (a real ``python -m tapas_mcp
serve`` subprocess) and over streamable HTTP behind a bearer token (a real ``serve --http``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator
from mcp import Client
from mcp_types import PromptReference

from tapas_bench.reliability.server import MCP_HEADERS, RawSession, ServerProc, raw_request, structured
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN
from tests.server.conftest import data
from tests.server.test_stdio import _read_until, _rpc
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM
from tests.workspaces._backends import rows_naming

pytestmark = pytest.mark.anyio

BAD_DOMAIN = "import os\nos.system('id')\n"
UNKNOWN_WS = "ws-aaaaaaaaaaaaaaaa"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _rows_naming(db: Path, ws: str) -> int:
    from tapas_mcp.workspaces import WorkspaceStore

    with WorkspaceStore(db) as store:
        return sum(rows_naming(store, ws).values())


def _error(result) -> dict:
    assert result.is_error and result.structured_content is None
    return json.loads(result.content[0].text)["error"]


async def test_delete_workspace_tool_in_process(server, settings):
    async with Client(server) as client:
        tools = {t.name: t for t in (await client.list_tools()).tools}
        tool = tools["delete_workspace"]
        wire = tool.model_dump(mode="json", by_alias=True, exclude_none=True)
        # destructive (destructiveHint defaults to true and is left out), not read-only, idempotent, closed world
        assert wire["annotations"].get("destructiveHint", True) is True
        assert wire["annotations"].get("readOnlyHint", False) is False
        assert wire["annotations"]["idempotentHint"] is True and wire["annotations"]["openWorldHint"] is False
        assert len(json.dumps(wire)) < 700  # short: tools/list is paid on every turn
        out_schema = Draft202012Validator(tool.output_schema)
        gen_schema = Draft202012Validator(tools["generate_domain"].output_schema)
        solve_schema = Draft202012Validator(tools["solve"].output_schema)

        # a rejected first submission: isError, a result that validates, no workspace anywhere
        rejected = await client.call_tool("generate_domain", {"code": BAD_DOMAIN})
        assert rejected.is_error and not list(gen_schema.iter_errors(rejected.structured_content))
        assert rejected.structured_content["workspace"] is None
        assert rejected.structured_content["created_workspace"] is False
        unsolvable = BW_PROBLEM.replace("(handempty))", ")")
        nosolve = await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": unsolvable})
        assert data(nosolve)["result"]["status"] == "unsolvable" and data(nosolve)["workspace"] is None
        assert not list(solve_schema.iter_errors(nosolve.structured_content))
        listed = json.loads((await client.read_resource("tapas://workspaces")).contents[0].text)
        assert listed == []

        keep = data(await client.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN}))["workspace"]
        ws = data(await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}))["workspace"]
        listed = {w["id"] for w in json.loads((await client.read_resource("tapas://workspaces")).contents[0].text)}
        assert listed == {keep, ws}

        gone = await client.call_tool("delete_workspace", {"workspace": ws})
        assert not gone.is_error and not list(out_schema.iter_errors(gone.structured_content))
        assert data(gone)["deleted"] == ws and data(gone)["removed"]["plans"] == 1
        assert _rows_naming(settings.db_path, ws) == 0  # the delete call itself is not logged under the id

        listed = {w["id"] for w in json.loads((await client.read_resource("tapas://workspaces")).contents[0].text)}
        assert listed == {keep}
        done = await client.complete(PromptReference(type="ref/prompt", name="adapt_domain"),
                                     {"name": "workspace", "value": "ws-"})
        assert done.completion.values == [keep]
        assert _error(await client.call_tool("get_workspace", {"workspace": ws}))["code"] == "not_found"
        with pytest.raises(Exception, match="was deleted"):
            await client.read_resource(f"tapas://workspaces/{ws}/plan")
        for bad in (ws, UNKNOWN_WS, "../../etc/passwd", ""):
            err = _error(await client.call_tool("delete_workspace", {"workspace": bad}))
            assert err["code"] == "not_found" and "no workspace" in err["message"], bad
        err = _error(await client.call_tool("delete_workspace", {}))
        assert err["code"] == "invalid_input"
        assert data(await client.call_tool("get_workspace", {"workspace": keep}))["versions"] == {"domain": 1}


def test_delete_workspace_over_stdio(tmp_path):
    home = tmp_path / "home"
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env["TAPAS_HOME"] = str(home)
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp", "serve"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    lines: list[bytes] = []

    def call(i: int, name: str, args: dict) -> dict:
        _rpc(proc, {"jsonrpc": "2.0", "id": i, "method": "tools/call", "params": {"name": name, "arguments": args}})
        return _read_until(proc, i, lines)["result"]

    def workspaces(i: int) -> list[dict]:
        _rpc(proc, {"jsonrpc": "2.0", "id": i, "method": "resources/read", "params": {"uri": "tapas://workspaces"}})
        return json.loads(_read_until(proc, i, lines)["result"]["contents"][0]["text"])

    try:
        _rpc(proc, {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
            "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "t", "version": "0"}}})
        assert "result" in _read_until(proc, 1, lines)
        _rpc(proc, {"jsonrpc": "2.0", "method": "notifications/initialized"})
        _rpc(proc, {"jsonrpc": "2.0", "id": 2, "method": "tools/list"})
        names = {t["name"] for t in _read_until(proc, 2, lines)["result"]["tools"]}
        assert "delete_workspace" in names

        rejected = call(3, "generate_domain", {"code": BAD_DOMAIN})
        assert rejected["isError"] is True and rejected["structuredContent"]["workspace"] is None
        assert workspaces(4) == []
        ws = call(5, "generate_domain", {"code": BLOCKSWORLD_DOMAIN})["structuredContent"]["workspace"]
        other = call(6, "load_pddl", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM})["structuredContent"]
        assert {w["id"] for w in workspaces(7)} == {ws, other["workspace"]}

        gone = call(8, "delete_workspace", {"workspace": ws})
        assert not gone.get("isError") and gone["structuredContent"]["deleted"] == ws
        assert [w["id"] for w in workspaces(9)] == [other["workspace"]]
        again = call(10, "delete_workspace", {"workspace": ws})
        assert again["isError"] is True and json.loads(again["content"][0]["text"])["error"]["code"] == "not_found"
        assert _rows_naming(home / "workspaces.sqlite3", ws) == 0
        assert _rows_naming(home / "workspaces.sqlite3", other["workspace"]) > 0
    finally:
        proc.stdin.close()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()
            proc.wait(30)


def test_delete_workspace_over_http_needs_the_token(tmp_path):
    token = "tok-" + "z" * 40
    with ServerProc(tmp_path / "home", args=("--token", token), token=token) as s:
        authed = RawSession(s.port, {"authorization": f"Bearer {token}"})
        authed.open()
        ws = structured(authed.tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN}))["workspace"]
        rejected = authed.tool("generate_domain", {"code": BAD_DOMAIN})
        assert rejected["isError"] is True and rejected["structuredContent"]["workspace"] is None

        # the same session's delete without (or with a wrong) token is refused before it reaches the tool
        body = json.dumps({"jsonrpc": "2.0", "id": 77, "method": "tools/call",
                           "params": {"name": "delete_workspace", "arguments": {"workspace": ws}}}).encode()
        for auth in ({}, {"authorization": "Bearer wrong"}):
            hdrs = {**MCP_HEADERS, "mcp-session-id": authed.session_id, "mcp-protocol-version": "2025-11-25", **auth}
            assert raw_request(s.port, "POST", "/mcp", body, hdrs)[0] == 401
        assert structured(authed.tool("get_workspace", {"workspace": ws}))["versions"] == {"domain": 1}

        gone = authed.tool("delete_workspace", {"workspace": ws})
        assert not gone.get("isError") and structured(gone)["deleted"] == ws
        missing = authed.tool("get_workspace", {"workspace": ws})
        assert missing["isError"] is True and structured(missing)["error"]["code"] == "not_found"
        _, msg = authed.call("resources/read", {"uri": "tapas://workspaces"})
        assert json.loads(msg["result"]["contents"][0]["text"]) == []
    assert _rows_naming(tmp_path / "home" / "workspaces.sqlite3", ws) == 0
