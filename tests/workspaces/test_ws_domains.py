"""Shared domains in the store: schema migration, numbered versions, head-only commits, links."""

from __future__ import annotations

import threading

import pytest

from tapas_mcp import errors
from tapas_mcp.workspaces import SCHEMA_VERSION, WorkspaceStore
from tests.workspaces._backends import back_to_schema_3, reopen, sql

D1 = "from unified_planning.shortcuts import *\nproblem = Problem('d')\n"
D2 = D1 + "# v2\n"
D3 = D1 + "# v3\n"


def _schema_2(store) -> None:
    """Turn a fresh database back into schema 2 (before shared domains)."""
    back_to_schema_3(store)
    for stmt in ("DROP TABLE workspace_domains", "DROP TABLE shared_domains", "UPDATE schema_version SET version = 2"):
        sql(store, stmt)


def test_a_schema_2_database_is_migrated_and_keeps_its_workspaces(store):
    assert SCHEMA_VERSION == 4
    ws = store.create("old").id
    store.commit(ws, "domain", D1)
    _schema_2(store)
    store.close()
    with reopen(store) as again:
        assert again.schema_version() == 4
        assert again.artifact(ws, "domain").text == D1
        assert again.domains() == []
        v = again.add_domain_version("blocks", "domain", D1, author="client", origin_workspace=ws, origin_version=1)
        assert (v.version, v.status, v.origin_workspace) == (1, "accepted", ws)


def test_versions_are_numbered_with_diffs_to_their_base(store):
    a = store.create().id
    v1 = store.add_domain_version("blocks", "domain", D1, author="client", reason="first", origin_workspace=a,
                                  description="blocks on a table")
    assert (v1.version, v1.base_version, v1.diff, v1.description) == (1, None, None, "blocks on a table")
    v2 = store.add_domain_version("blocks", "domain", D2, author="client", base_version=1, status="proposed")
    assert (v2.version, v2.status, v2.decided_at) == (2, "proposed", None)
    assert "+# v2" in v2.diff and "blocks v1" in v2.diff
    assert store.domain_version("blocks").version == 1  # the head is the newest accepted version
    # a proposal on the head is allowed while another is pending; accepting one makes the other stale
    v3 = store.add_domain_version("blocks", "domain", D3, author="client", base_version=1, status="proposed")
    ok = store.decide_domain_version("blocks", 3, accept=True, reason="looks right")
    assert (ok.status, ok.status_reason) == ("accepted", "looks right") and store.domain_version("blocks").version == 3
    with pytest.raises(errors.Conflict) as exc:
        store.decide_domain_version("blocks", 2, accept=True)
    assert exc.value.details["winner"]["version"] == 3
    assert store.decide_domain_version("blocks", 2, accept=False, reason="stale").status == "rejected"
    with pytest.raises(errors.Conflict, match="rejected, not proposed"):
        store.decide_domain_version("blocks", 2, accept=True)
    assert [v.status for v in store.domain_versions("blocks")] == ["accepted", "rejected", "accepted"]
    info = store.domains()[0]
    assert (info.name, info.head, info.versions, info.rejected, info.proposed) == ("blocks", 3, 3, 1, 0)
    assert v3.text == D3 and store.domain_versions("blocks")[0].text is None


def test_a_name_is_published_once_and_kinds_do_not_mix(store):
    store.add_domain_version("blocks", "domain", D1, author="client")
    with pytest.raises(errors.Conflict, match="exists"):
        store.add_domain_version("blocks", "domain", D2, author="client")
    with pytest.raises(errors.InvalidInput, match="holds domain"):
        store.add_domain_version("blocks", "domain_pddl", "(define (domain x))", author="client", base_version=1)
    with pytest.raises(errors.NotFound, match="no version 7"):
        store.add_domain_version("blocks", "domain", D2, author="client", base_version=7)


@pytest.mark.parametrize("name", ["", "Blocks", "a b", "../x", "a" * 65, "x\x00", "-x", 3, None, "blocks\n"])
def test_malformed_names_are_refused(store, name):
    with pytest.raises(errors.InvalidInput, match="shared-domain name"):
        store.add_domain_version(name, "domain", D1, author="client")
    with pytest.raises(errors.InvalidInput):
        store.domain_version(name)


def test_sizes_are_capped(tapas_home):
    with WorkspaceStore(tapas_home / "caps.db", max_code_bytes=100) as s:
        with pytest.raises(errors.InvalidInput, match="too large"):
            s.add_domain_version("blocks", "domain", "x" * 101, author="client")
        with pytest.raises(errors.InvalidInput, match="description"):
            s.add_domain_version("blocks", "domain", "x", author="client", description="d" * 100_001)
        assert s.domains() == []


def test_unknown_refs_list_what_exists(store):
    with pytest.raises(errors.NotFound, match="publish one"):
        store.domain_version("blocks")
    store.add_domain_version("blocks", "domain", D1, author="client")
    store.add_domain_version("grippers", "domain", D1, author="client")
    with pytest.raises(errors.NotFound) as exc:
        store.domain_version("tower")
    assert exc.value.details["known_names"] == ["blocks", "grippers"]
    with pytest.raises(errors.NotFound, match="no version 4") as exc:
        store.domain_version("blocks", 4)
    assert exc.value.details["versions"] == [1]


def test_links_follow_the_accepted_version_of_their_own_change(store):
    store.add_domain_version("blocks", "domain", D1, author="client")
    b, _ = store.create_with([("domain", D1, "client", "from blocks@1")], domain_ref=("blocks", 1))
    assert store.domain_link(b.id).model_dump() == {"name": "blocks", "started_version": 1, "version": 1}
    store.add_domain_version("blocks", "domain", D2, author="client", base_version=1, origin_workspace=b.id)
    assert store.domain_link(b.id).version == 2 and store.domain_link(b.id).started_version == 1
    assert [w for w, _ in store.domain_users("blocks")] == [b.id]
    assert store.domain_link(store.create().id) is None
    store.delete(b.id)  # the versions stay, without the deleted id
    assert store.domain_version("blocks", 2).origin_workspace is None and store.domain_users("blocks") == []


def test_two_connections_committing_on_version_1_make_one_version_2(store):
    """Two store objects (two connection pools, as two processes would have) race to accept a change
    based on version 1: exactly one becomes version 2, the other is a conflict naming it."""
    store.add_domain_version("blocks", "domain", D1, author="client")
    ws = [store.create().id, store.create().id]
    stores = [reopen(store), reopen(store)]
    barrier, outcomes = threading.Barrier(2), [None, None]

    def race(i: int) -> None:
        barrier.wait()
        try:
            outcomes[i] = stores[i].add_domain_version("blocks", "domain", (D2, D3)[i], author="client",
                                                       base_version=1, origin_workspace=ws[i])
        except errors.Conflict as exc:
            outcomes[i] = exc

    threads = [threading.Thread(target=race, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for s in stores:
        s.close()
    won = [o for o in outcomes if not isinstance(o, Exception)]
    lost = [o for o in outcomes if isinstance(o, errors.Conflict)]
    assert len(won) == 1 and len(lost) == 1 and won[0].version == 2
    assert lost[0].details["winner"] == {"version": 2, "origin_workspace": won[0].origin_workspace,
                                         "author": "client", "reason": ""}
    assert [v.version for v in store.domain_versions("blocks")] == [1, 2]


@pytest.mark.parametrize("kw, match", [
    ({"text": "  \n"}, "empty"), ({"text": "x\x00"}, "NUL"), ({"author": "a b"}, "invalid author"),
    ({"kind": "goal"}, "UP 'domain' code or 'domain_pddl'"), ({"reason": "r" * 4001}, "reason is longer"),
    ({"status": "maybe"}, "status must be"), ({"origin_workspace": "ws-bad"}, "malformed workspace id"),
])
def test_bad_versions_are_refused_and_write_nothing(store, kw, match):
    args = {"kind": "domain", "text": D1, "author": "client", **kw}
    with pytest.raises(errors.InvalidInput, match=match):
        store.add_domain_version("blocks", args.pop("kind"), args.pop("text"), **args)
    assert store.domains() == []
