"""Owners in the shared store (both backends): each owner sees only its workspaces, another owner's id
answers exactly like an unknown one; shared domains stay shared; the world lease of execute_plan."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from tapas_mcp import errors
from tapas_mcp.workspaces import DEFAULT_OWNER, WorkspaceStore, new_workspace_id
from tapas_mcp.workspaces import leases as leases_mod
from tapas_mcp.workspaces.checks import _now
from tests.workspaces._backends import back_to_schema_3, reopen, sql

CODE = "from unified_planning.shortcuts import *\nproblem = Problem('p')\n"


def _not_found_as_unknown(call, ws: str) -> dict:
    """Run ``call(ws)``: it must raise NotFound; returns its info without the id (to compare)."""
    with pytest.raises(errors.NotFound) as exc:
        call(ws)
    info = exc.value.to_info().model_dump()
    return {k: (str(v).replace(ws, "<ws>") if k != "details" else {kk: vv for kk, vv in v.items() if kk != "workspace_id"})
            for k, v in info.items()}


def test_an_old_database_is_migrated_and_its_rows_are_the_default_owners(store):
    ws = store.create("before owners").id
    store.commit(ws, "domain", CODE)
    store.log_call(ws, "solve", {}, "ok", 0.1)
    back_to_schema_3(store)
    store.close()
    with reopen(store) as again:
        assert again.owner == DEFAULT_OWNER and again.get(ws).title == "before owners"
        assert [w.id for w in again.list()] == [ws] and len(again.calls()) == 1
        assert sql(again, "SELECT owner FROM workspaces", write=False) == [(DEFAULT_OWNER,)]
        assert again.for_owner("alice").list() == [] and again.for_owner("alice").calls() == []


def test_another_owners_workspace_answers_like_an_unknown_id(store):
    alice, bob = store.for_owner("alice"), store.for_owner("bob")
    assert store.for_owner("alice") is alice and alice.for_owner(DEFAULT_OWNER).owner == DEFAULT_OWNER
    ws = alice.create("alice's").id
    alice.commit(ws, "domain", CODE)
    alice.record_plan(ws, {"status": "solved"}, {"domain": 1})
    alice.set_state(ws, {"agents": {"pending": {"token": "t"}}})
    alice.log_call(ws, "solve", {}, "ok", 0.1)
    unknown = new_workspace_id()
    for call in (bob.get, lambda w: bob.artifact(w, "domain"), bob.current, bob.history, bob.current_versions,
                 bob.latest_plan, bob.get_state, lambda w: bob.set_state(w, {}), lambda w: bob.commit(w, "goal", CODE),
                 bob.calls, bob.delete, lambda w: bob.update(w, title="mine"), bob.domain_link,
                 lambda w: bob.record_build(w, {"ok": True}), lambda w: bob.ensure(w),
                 lambda w: bob.lease(w, "execute_plan").__enter__()):
        assert _not_found_as_unknown(call, ws) == _not_found_as_unknown(call, unknown)
    assert not bob.exists(ws) and alice.exists(ws) and not store.exists(ws)
    assert bob.list() == [] and bob.count() == 0 and bob.idle("9999") == [] and store.list() == []
    assert [w.id for w in alice.list()] == [ws] and alice.count() == 1
    # nothing of alice's changed, and bob's attempts are in bob's log only (the id as an argument)
    assert alice.get_state(ws).state == {"agents": {"pending": {"token": "t"}}} and alice.get(ws).title == "alice's"
    assert [c.tool for c in alice.calls()] == ["solve"]
    bob.log_call(ws, "get_workspace", {}, "not_found")
    assert [c.tool for c in alice.calls(ws)] == ["solve"] and bob.calls()[0].workspace_id is None


def test_a_deleted_workspace_is_deleted_only_for_its_owner(store):
    alice, bob = store.for_owner("alice"), store.for_owner("bob")
    ws = alice.create().id
    alice.delete(ws)
    with pytest.raises(errors.NotFound, match="was deleted"):
        alice.get(ws)
    with pytest.raises(errors.NotFound, match="does not exist") as exc:
        bob.get(ws)
    assert "deleted" not in exc.value.details


def test_shared_domains_are_shared_but_name_only_the_viewers_workspaces(store):
    alice, bob = store.for_owner("alice"), store.for_owner("bob")
    a = alice.create().id
    alice.commit(a, "domain", CODE)
    alice.add_domain_version("blocks", "domain", CODE, author="client", origin_workspace=a, origin_version=1)
    alice.relink_domain(a, "blocks", 1)
    b, _ = bob.create_with([("domain", CODE, "client", "")], domain_ref=("blocks", 1))
    # bob reads and builds on alice's domain; he is never shown her workspace, she never his
    assert bob.domain_version("blocks").text == CODE and bob.domain_version("blocks").origin_workspace is None
    assert alice.domain_version("blocks").origin_workspace == a
    assert [w for w, _ in alice.domain_users("blocks")] == [a] and [w for w, _ in bob.domain_users("blocks")] == [b.id]
    assert alice.domains()[0].workspaces == 1 and bob.domains()[0].workspaces == 1
    alice.add_domain_version("blocks", "domain", CODE + "# v2\n", author="client", base_version=1, origin_workspace=a)
    with pytest.raises(errors.Conflict) as exc:  # the winner is named by version and author, not by her workspace
        bob.add_domain_version("blocks", "domain", CODE + "# b\n", author="client", base_version=1,
                               status="proposed", origin_workspace=b.id)
    assert a not in exc.value.message and exc.value.details["winner"]["origin_workspace"] is None
    # each version records its author's owner
    assert sql(store, "SELECT version, owner FROM shared_domains ORDER BY version", write=False) == [
        (1, "alice"), (2, "alice")]


def test_owner_names_are_checked(store):
    for bad in ("", "a b", "-x", "x" * 65, None, "ä"):
        with pytest.raises(errors.InvalidInput):
            store.for_owner(bad)
    with pytest.raises(errors.InvalidInput):
        WorkspaceStore(":memory:", owner="no spaces")


# ------------------------------------------------------------------------------------ world lease


def test_one_world_lease_across_stores_on_one_database(store):
    other = reopen(store)  # a second runtime (or replica) over the same database
    try:
        with store.world_lease("blocks"):
            with pytest.raises(errors.Busy, match="blocks world") as exc:
                with other.world_lease("blocks"):
                    pass  # pragma: no cover
            assert exc.value.details == {"world": "blocks"}
            with other.world_lease("kitchen"):  # another world is free
                pass
        with other.world_lease("blocks"):  # released on exit
            pass
        with pytest.raises(RuntimeError):  # and on an error
            with store.world_lease("blocks"):
                raise RuntimeError("boom")
        with other.world_lease("blocks"):
            pass
        assert sql(store, "SELECT COUNT(*) FROM world_leases", write=False) == [(0,)]
    finally:
        other.close()


def test_a_dead_holders_world_lease_is_taken_over(store):
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(proc.stdout)
    import socket

    now = _now()
    sql(store, "INSERT INTO world_leases(world, token, holder, host, pid, created_at, renewed_at) VALUES "
               "(?, 'x', 'execute_plan', ?, ?, ?, ?)", ("blocks", socket.gethostname(), dead, now, now))
    sql(store, "INSERT INTO world_leases(world, token, holder, host, pid, created_at, renewed_at) VALUES "
               "(?, 'y', 'execute_plan', 'elsewhere', 1, ?, ?)", ("kitchen", now, now))
    sql(store, "INSERT INTO world_leases(world, token, holder, host, pid, created_at, renewed_at) VALUES "
               "(?, 'z', 'execute_plan', 'elsewhere', 1, ?, ?)", ("old", now, "2000-01-01T00:00:00+00:00"))
    with store.world_lease("blocks"):  # same host, pid gone
        pass
    with store.world_lease("old"):  # not renewed within the bound
        pass
    with pytest.raises(errors.Busy):  # another host, renewed just now: live
        with store.world_lease("kitchen"):
            pass  # pragma: no cover


def test_a_held_world_lease_is_renewed(store, monkeypatch):
    monkeypatch.setattr(leases_mod, "WORLD_LEASE_RENEW_S", 0.05)
    with store.world_lease("blocks"):
        first = sql(store, "SELECT renewed_at FROM world_leases", write=False)[0][0]
        renewed = threading.Event()
        for _ in range(100):
            if sql(store, "SELECT renewed_at FROM world_leases", write=False)[0][0] > first:
                renewed.set()
                break
            threading.Event().wait(0.05)
        assert renewed.is_set()


def test_world_lease_names_are_checked(store):
    for bad in ("", "a b", "x" * 200, None):
        with pytest.raises(errors.InvalidInput):
            with store.world_lease(bad):
                pass  # pragma: no cover


def test_db_migrate_carries_the_owners(store, tmp_path):
    """copy_store (``tapas-mcp db migrate``) keeps each row's owner: alice's workspace is hers in the
    target too, with her call log and her domain version, and nobody else's."""
    from tapas_mcp.workspaces.copy import copy_store

    with WorkspaceStore(tmp_path / "source.sqlite3") as source:
        alice = source.for_owner("alice")
        ws = alice.create("alice's").id
        alice.commit(ws, "domain", CODE)
        alice.log_call(ws, "solve", {}, "ok", 0.1)
        alice.add_domain_version("blocks", "domain", CODE, author="client", origin_workspace=ws, origin_version=1)
        source.create("default's")
        with source.world_lease("blocks"):
            report = copy_store(source, store)
    assert report["tables"]["world_leases"]["rows"] == 1
    mine = store.for_owner("alice")
    assert [w.id for w in mine.list()] == [ws] and [c.tool for c in mine.calls()] == ["solve"]
    assert mine.domain_version("blocks").origin_workspace == ws and store.domain_version("blocks").origin_workspace is None
    assert [w.title for w in store.list()] == ["default's"] and store.for_owner("bob").list() == []
