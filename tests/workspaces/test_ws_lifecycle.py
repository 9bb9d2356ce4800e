"""Workspace store lifecycle: deleting leaves no row of the id in any table, leases block deletion
(in this process and in another one; a dead holder's lease does not), a workspace and its first
versions are created in one transaction, and the conditions gc relies on are checked atomically."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest

from tapas_mcp import errors
from tapas_mcp.workspaces import SCHEMA_VERSION, WorkspaceStore, new_workspace_id
from tests.workspaces._backends import back_to_schema_3, driver_error, reopen, rows_naming, sql, target_of

REPO = Path(__file__).resolve().parents[2]
CODE = "problem = Problem('p')\n"


def _full(store: WorkspaceStore, title: str = "t") -> str:
    ws = store.create(title).id
    store.commit(ws, "domain", CODE)
    store.commit(ws, "domain", CODE + "# v2\n")
    store.record_build(ws, {"ok": True, "stage": "domain"}, {"domain": 2})
    store.record_plan(ws, {"status": "solved"}, {"domain": 2})
    store.set_state(ws, {"agents": {"pending": {"token": "x"}}})
    store.log_call(ws, "solve", {"planner": "auto"}, "ok", 0.1)
    return ws


def test_schema_has_leases_and_an_old_database_is_migrated(store):
    assert SCHEMA_VERSION >= 2 and store.schema_version() == SCHEMA_VERSION
    ws = store.create("old").id
    back_to_schema_3(store)
    for stmt in ("DROP TABLE leases", "DROP TABLE deleted_workspaces",  # back to schema 1: no leases table
                 "DROP TABLE workspace_domains", "DROP TABLE shared_domains",  # schema 3 (shared domains)
                 "UPDATE schema_version SET version = 1"):
        sql(store, stmt)
    store.close()
    again = reopen(store)
    try:
        assert again.schema_version() == SCHEMA_VERSION and again.get(ws).title == "old"
        with again.lease(ws, "execute_plan"):
            pass
    finally:
        again.close()


def test_delete_leaves_no_row_naming_the_id_and_keeps_the_others(store):
    ws, other = _full(store), _full(store, "other")
    # a call logged while the id was unknown keeps it in its arguments only
    unknown = new_workspace_id()
    store.log_call(unknown, "get_workspace", {}, "not_found", 0.0)
    store.delete(_full(store))  # unrelated
    before_other = rows_naming(store, other)
    assert rows_naming(store, ws)["artifacts"] == 2

    removed = store.delete(ws)

    assert removed == {"artifacts": 2, "builds": 1, "plans": 1, "leases": 0, "calls": 1, "workspace_domains": 0}
    assert not any(rows_naming(store, ws).values()), rows_naming(store, ws)
    assert rows_naming(store, other) == before_other
    assert [w.id for w in store.list()] == [other] and store.count() == 1
    assert store.current_versions(other) == {"domain": 2} and store.get_state(other).state
    with pytest.raises(errors.NotFound):
        store.get(ws)
    with pytest.raises(errors.NotFound):
        store.delete(ws)
    with pytest.raises(errors.InvalidInput):
        store.delete("ws-../../etc")
    # the unknown id's log line: removed with a workspace of that id only (there is none)
    assert any(c.args.get("_workspace") == unknown for c in store.calls())


def test_a_deleted_id_is_known_as_deleted_but_not_kept(store):
    ws = _full(store)
    store.delete(ws)
    with pytest.raises(errors.NotFound) as exc:
        store.get(ws)
    assert "was deleted" in exc.value.message and exc.value.details["deleted"] is True
    with pytest.raises(errors.NotFound) as exc:
        store.get(new_workspace_id())
    assert "does not exist" in exc.value.message
    # a call that was still running on it when it went is logged without the id
    store.log_call(ws, "solve", {"planner": "auto"}, "not_found", 1.0)
    assert store.calls(limit=1)[0].args["_workspace"] == "(deleted)"
    assert not any(rows_naming(store, ws).values())


def test_delete_removes_log_lines_that_name_the_id_in_their_arguments(store):
    ws = store.create().id
    cid = store.log_call(ws, "solve", {}, "ok", 0.0)
    # as a call logged while the workspace was unknown
    sql(store, "UPDATE calls SET workspace_id = NULL, args = ? WHERE id = ?", (json.dumps({"_workspace": ws}), cid))
    assert store.delete(ws)["calls"] == 1
    assert not any(rows_naming(store, ws).values())


def test_create_with_is_one_transaction(store):
    info, (d, p) = store.create_with([("domain_pddl", "(define (domain d))", "client", "loaded"),
                                      ("problem_pddl", "(define (problem p))", "client", "loaded")], "pddl one")
    assert info.versions == {"domain_pddl": 1, "problem_pddl": 1} and info.source == "pddl" and info.title == "pddl one"
    assert (d.version, d.text, d.reason, p.kind) == (1, "(define (domain d))", "loaded", "problem_pddl")
    n = store.count()
    small = reopen(store, max_text_bytes=100)
    try:
        with pytest.raises(errors.InvalidInput):  # the second text is too large: nothing is created
            small.create_with([("domain_pddl", "(d)", "client", ""), ("problem_pddl", "x" * 200, "client", "")])
        with pytest.raises(errors.InvalidInput):
            small.create_with([("domain", CODE, "bad author!", "")])
        with pytest.raises(errors.InvalidInput):
            small.create_with([])
        with pytest.raises(errors.InvalidInput):
            small.create_with([("domain", CODE, "client", ""), ("domain", CODE, "client", "")])
    finally:
        small.close()
    assert store.count() == n


def test_create_with_failing_inside_the_transaction_leaves_nothing(store, monkeypatch):
    n = store.count()
    real = WorkspaceStore._info

    error = driver_error(store)

    def boom(self, conn, row):  # fails after the INSERTs, inside the transaction
        raise error

    monkeypatch.setattr(WorkspaceStore, "_info", boom)
    with pytest.raises(errors.TapasError):
        store.create_with([("domain", CODE, "client", "")])
    monkeypatch.setattr(WorkspaceStore, "_info", real)
    assert store.count() == n
    assert sql(store, "SELECT COUNT(*) FROM artifacts")[0][0] == 0


def test_lease_blocks_delete_until_released(store):
    ws = _full(store)
    with store.lease(ws, "execute_plan"):
        with pytest.raises(errors.Busy) as exc:
            store.delete(ws)
        assert "execute_plan" in exc.value.message and exc.value.details["workspace"] == ws
        assert store.current_versions(ws) == {"domain": 2}  # nothing was removed
    assert store.delete(ws)["artifacts"] == 2
    with pytest.raises(errors.NotFound):
        with store.lease(ws, "execute_plan"):
            pass  # pragma: no cover
    with pytest.raises(errors.NotFound):
        with store.lease(new_workspace_id(), "execute_plan"):
            pass  # pragma: no cover


def test_lease_of_a_dead_process_is_stale(store):
    ws = _full(store)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    sql(store, "INSERT INTO leases(workspace_id, holder, host, pid, created_at) VALUES (?, 'execute_plan', ?, ?, 'x')",
        (ws, socket.gethostname(), dead.pid))
    assert store.delete(ws)["leases"] == 1


def test_a_lease_older_than_the_maximum_age_is_stale(store):
    ws = _full(store)
    with store.lease(ws, "execute_plan") as lease_id:  # this process is alive, but the lease is 13 h old
        old = (datetime.now(timezone.utc) - timedelta(hours=13)).isoformat()
        sql(store, "UPDATE leases SET created_at = ? WHERE id = ?", (old, lease_id))
        assert store.delete(ws)["leases"] == 1


def test_lease_held_by_another_process(store, tmp_path):
    ws = _full(store)
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(REPO)!r})
        from tapas_mcp.workspaces import WorkspaceStore
        s = WorkspaceStore({target_of(store)!r})
        with s.lease({ws!r}, "execute_plan"):
            print("leased", flush=True)
            time.sleep(600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "leased"
        with pytest.raises(errors.Busy):
            store.delete(ws)
        proc.kill()  # kill -9: the lease is never released, but its process is gone
        proc.wait(30)
        assert store.delete(ws)["artifacts"] == 2
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def test_delete_conditions_are_checked_in_its_transaction(store):
    ws = store.create().id
    cutoff = datetime.now(timezone.utc).isoformat(timespec="microseconds")
    later = store.create().id
    with pytest.raises(errors.Conflict):
        store.delete(later, updated_before=cutoff)
    store.commit(ws, "domain", CODE)  # ws is now newer than the cutoff too
    with pytest.raises(errors.Conflict):
        store.delete(ws, updated_before=cutoff)
    with pytest.raises(errors.Conflict):
        store.delete(ws, only_if_empty=True)
    assert store.exists(ws) and store.exists(later)
    assert store.delete(later, only_if_empty=True)["artifacts"] == 0
    future = (datetime.now(timezone.utc) + timedelta(seconds=5)).isoformat()
    assert store.delete(ws, updated_before=future)["artifacts"] == 1


def test_idle_lists_old_workspaces_oldest_first(store):
    empty = store.create("empty").id
    accepted = store.create("accepted").id
    store.commit(accepted, "domain", CODE)
    cutoff = (datetime.now(timezone.utc) + timedelta(seconds=1)).isoformat()
    assert [w.id for w in store.idle(cutoff)] == [empty]
    assert [w.id for w in store.idle(cutoff, include_accepted=True)] == [empty, accepted]
    assert store.idle("2000-01-01T00:00:00+00:00", include_accepted=True) == []
    with pytest.raises(errors.InvalidInput):
        store.idle("")


def test_concurrent_commit_and_delete_leave_all_or_nothing(store):
    """Writers racing a delete: afterwards the id is in no table (the writers' late commits fail
    with not_found instead of re-creating rows)."""
    ws = _full(store)
    stop = threading.Event()
    outcomes: list[str] = []

    def writer(i: int) -> None:
        n = 0
        while not stop.is_set():
            n += 1
            try:
                store.commit(ws, "domain", f"{CODE}# {i} {n}\n")
                store.record_plan(ws, {"status": "solved"})
                outcomes.append("ok")
            except errors.NotFound:
                outcomes.append("not_found")
                return

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    while len(outcomes) < 10:
        time.sleep(0.01)
    store.delete(ws)
    stop.set()
    for t in threads:
        t.join(30)
    assert "not_found" in outcomes
    assert not any(rows_naming(store, ws).values())
    assert store.count() == 0
