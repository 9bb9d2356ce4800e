"""`tapas-mcp db migrate --from sqlite:PATH --to postgresql://…`: a SQLite home made through the ops
layer (a solved PDDL workspace, a shared domain published from it, a call log and a state) is copied,
read back equal table by table and call by call, and a runtime on the URL serves it (view, solve), and
so does a `serve --http --stateless` replica process started on the URL (over MCP)."""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
from pathlib import Path

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.ops import domain_ops, planning_ops
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.workspaces import WorkspaceStore
from tapas_mcp.workspaces.copy import TABLES, table_digests
from mcp import Client
from mcp.client.streamable_http import streamable_http_client

from tests.server._replicas import replicas
from tests.server.conftest import data
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

pytestmark = pytest.mark.anyio
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "tapas_mcp", "db", "migrate", *args], capture_output=True, text=True,
                          timeout=300, env=env, stdin=subprocess.DEVNULL)


def _everything(store: WorkspaceStore, ws: str) -> dict:
    """What a client can read of a workspace and of the shared domains, as plain data."""
    dump = lambda items: [i.model_dump() for i in items]  # noqa: E731
    return {
        "list": dump(store.list()), "current": {k: v.model_dump() for k, v in store.current(ws).items()},
        "history": dump(store.history(ws, include_text=True)), "plans": dump(store.plans(ws)),
        "builds": dump(store.builds(ws)), "calls": dump(store.calls()), "state": store.get_state(ws).model_dump(),
        "domains": dump(store.domains()), "versions": dump(store.domain_versions("blocks", include_text=True)),
        "link": store.domain_link(ws).model_dump(),
    }


async def test_a_sqlite_home_is_copied_verified_and_served_from_postgres(pg_url, tmp_path):
    home = tmp_path / "home"
    rt = Runtime.open(load_settings(env={}, home=str(home), sandbox_workers=1))
    try:
        loaded = await planning_ops.load_pddl(rt, BW_DOMAIN, BW_PROBLEM, title="blocks")
        ws = loaded.workspace
        solved = await planning_ops.solve(rt, workspace=ws)
        assert solved.result.status == "solved"
        domain_ops.publish_domain(rt, ws, "blocks")
        rt.store.log_call(ws, "solve", {"planner": "auto"}, "ok", 0.25)
        rt.store.log_call(None, "list_workspaces", {}, "ok", 0.01)
        rt.store.set_state(ws, {"agents": {"note": "kept"}})
        gone = rt.store.create("deleted").id
        rt.store.delete(gone)
        before = _everything(rt.store, ws)
        digests = table_digests(rt.store)
        view_before = planning_ops.view(rt, ws).model_dump()
    finally:
        rt.close()
    db = home / "workspaces.sqlite3"
    assert digests["plans"]["rows"] == 1 and digests["shared_domains"]["rows"] == 1
    assert digests["deleted_workspaces"]["rows"] == 1 and digests["workspace_domains"]["rows"] == 1

    done = _cli("--from", f"sqlite:{db}", "--to", pg_url, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["tables"] == digests and report["replaced"] is False and "***" in report["to"]
    assert pg_url.split("@")[0].split(":")[-1] not in done.stdout  # no password in the report

    with WorkspaceStore(pg_url) as pg:
        assert pg.backend == "postgresql"
        assert table_digests(pg) == digests
        assert _everything(pg, ws) == before
        with pytest.raises(Exception, match="was deleted"):
            pg.get(gone)

    # a runtime on the URL (a fresh home: no SQLite file) serves the migrated workspace
    other_home = tmp_path / "replica"
    rt = Runtime.open(load_settings(env={"TAPAS_DB_URL": pg_url}, home=str(other_home), sandbox_workers=1))
    try:
        assert rt.store.backend == "postgresql"
        assert planning_ops.view(rt, ws).model_dump() == view_before
        again = await planning_ops.solve(rt, workspace=ws)
        assert again.result.status == "solved" and again.result.plan == solved.result.plan
        plans = rt.store.plans(ws)
        assert [p.id for p in plans] == [plans[1].id + 1, plans[1].id]  # new ids follow the copied ones
        assert rt.store.log_call(ws, "solve", {}, "ok", 0.1) > max(c["id"] for c in before["calls"])
    finally:
        rt.close()
    assert not (other_home / "workspaces.sqlite3").exists()

    # a replica process on the URL (its own empty home) serves the migrated workspace over MCP
    store_env = {"TAPAS_DB_URL": pg_url, "TAPAS_HOME": str(tmp_path / "r-home"),
                 "TAPAS_HTTP_STATE_KEY": secrets.token_urlsafe(32)}
    with replicas({"r": ({}, 0, {}, [])}, store_env, tmp_path) as ports:
        async with Client(streamable_http_client(f"http://127.0.0.1:{ports['r']}/mcp")) as client:
            seen = data(await client.call_tool("get_workspace", {"workspace": ws}))
            listed = (await client.read_resource("tapas://workspaces")).contents[0].text
    assert (seen["workspace"], seen["title"], seen["versions"]) == (ws, "blocks", view_before["versions"])
    assert seen["last_plan_status"] == "solved" and seen["has_complete_model"] == view_before["has_complete_model"]
    assert ws in listed

    # a second run refuses (the target holds data) and changes nothing; --force replaces it
    refused = _cli("--from", f"sqlite:{db}", "--to", pg_url)
    assert refused.returncode == 2 and "[conflict]" in refused.stderr and "already holds data" in refused.stderr
    with WorkspaceStore(pg_url) as pg:
        assert len(pg.plans(ws)) == 2
    forced = _cli("--from", f"sqlite:{db}", "--to", pg_url, "--force")
    assert forced.returncode == 0, forced.stderr
    assert "replaced what the target held" in forced.stdout and forced.stdout.count("verified") == len(TABLES)
    with WorkspaceStore(pg_url) as pg:
        assert table_digests(pg) == digests and len(pg.plans(ws)) == 1


def test_bad_arguments_are_structured_errors(tmp_path):
    missing = _cli("--from", f"sqlite:{tmp_path / 'nope.sqlite3'}", "--to", "postgresql://u:p@127.0.0.1:1/db")
    assert missing.returncode == 2 and "[not_found] no SQLite workspace database" in missing.stderr
    db = tmp_path / "h" / "workspaces.sqlite3"
    WorkspaceStore(db).close()
    bad_to = _cli("--from", f"sqlite:{db}", "--to", "mysql://u:secret@h/db")
    assert bad_to.returncode == 2 and "[config_error]" in bad_to.stderr and "secret" not in bad_to.stderr
    to_sqlite = _cli("--from", f"sqlite:{db}", "--to", str(db))
    assert to_sqlite.returncode == 2 and "postgresql:// URL" in to_sqlite.stderr
    no_target = _cli("--from", f"sqlite:{db}")
    assert no_target.returncode == 2 and "no target" in no_target.stderr


def test_an_unreachable_target_is_a_structured_error(tmp_path):
    pytest.importorskip("psycopg")
    db = tmp_path / "h" / "workspaces.sqlite3"
    WorkspaceStore(db).close()
    down = _cli("--from", f"sqlite:{db}", "--to", "postgresql://u:secret@127.0.0.1:1/db?connect_timeout=2")
    assert down.returncode == 2 and "[storage_error] cannot reach the workspace database" in down.stderr
    assert "secret" not in down.stderr


def test_a_target_at_a_newer_schema_is_refused(pg_url, tmp_path):
    from tests.workspaces._backends import sql

    with WorkspaceStore(pg_url) as pg:
        sql(pg, "UPDATE schema_version SET version = version + 1")
    db = tmp_path / "h" / "workspaces.sqlite3"
    WorkspaceStore(db).close()
    newer = _cli("--from", f"sqlite:{db}", "--to", pg_url)
    assert newer.returncode == 2 and "[config_error]" in newer.stderr and "newer than this TAPAS-MCP" in newer.stderr
