"""Workspace store: CRUD, versions and diffs, conflicts, ids, builds/plans/calls/state, limits."""

from __future__ import annotations

import os
import sqlite3
import stat

import pytest

from tapas_mcp import errors
from tapas_mcp.results import ModelBuild, PlanStep, SolveResult
from tests.workspaces._backends import reopen, sql
from tapas_mcp.workspaces import (
    SCHEMA_VERSION,
    ArtifactVersion,
    WorkspaceInfo,
    WorkspaceStore,
    new_workspace_id,
    sha256_text,
    validate_workspace_id,
)

DOMAIN_V1 = """from unified_planning.shortcuts import *
Block = UserType("Block")
on = Fluent("on", BoolType(), x=Block, y=Block)
problem = Problem("blocks")
problem.add_fluent(on, default_initial_value=False)
"""
DOMAIN_V2 = DOMAIN_V1.replace('problem = Problem("blocks")', 'clear = Fluent("clear", BoolType(), x=Block)\nproblem = Problem("blocks")')


# ---------------------------------------------------------------------------- files and schema


def test_the_runtime_opens_the_store_with_the_configured_caps(tapas_home):
    """The server's store (Runtime.open) takes the text caps from the settings (as `tapas-mcp gc` does): a
    raised TAPAS_MAX_PDDL_BYTES is not refused by the store at the old default."""
    from tapas_mcp.config import load_settings
    from tapas_mcp.ops.runtime import Runtime

    settings = load_settings(home=str(tapas_home), max_pddl_bytes=3_000_000, max_code_bytes=123_456)

    class _NoPool:  # the store is what is checked; no sandbox zygotes are started
        def close(self) -> None:
            pass

    rt = Runtime.open(settings, pool=_NoPool())
    try:
        assert (rt.store.max_text_bytes, rt.store.max_code_bytes) == (3_000_000, 123_456)
        ws = rt.store.create().id
        assert rt.store.commit(ws, "domain_pddl", "x" * 2_500_000, author="client", reason="big").version == 1
    finally:
        rt.close()


def test_db_created_under_home_private(tapas_home):
    from tapas_mcp.config import load_settings

    settings = load_settings(home=str(tapas_home / "sub" / "dir"))
    with WorkspaceStore.from_settings(settings) as store:
        store.create()
        assert settings.db_path.is_file()
        for d in (tapas_home / "sub", tapas_home / "sub" / "dir"):
            assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
        assert stat.S_IMODE(os.stat(settings.db_path).st_mode) == 0o600
        assert store.schema_version() == SCHEMA_VERSION
        assert store.max_text_bytes == settings.max_pddl_bytes
        assert store.max_code_bytes == settings.max_code_bytes
        ws = store.create()
        with pytest.raises(errors.InvalidInput, match="too large"):
            store.commit(ws.id, "domain", "x" * (settings.max_code_bytes + 1))
        store.commit(ws.id, "domain_pddl", "x" * (settings.max_code_bytes + 1))
        for suffix in ("-wal", "-shm"):
            side = settings.db_path.with_name(settings.db_path.name + suffix)
            if side.exists():
                assert stat.S_IMODE(os.stat(side).st_mode) & 0o077 == 0, suffix


def test_pragmas(sqlite_store):
    store = sqlite_store
    conn = sqlite3.connect(store.db_path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    c = store._db.acquire()
    try:
        assert c.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
        assert c.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert c.execute("PRAGMA busy_timeout").fetchone()[0] >= 1000
    finally:
        store._db.release(c)


def test_reopen_keeps_data_and_schema(store):
    ws = store.create("persist")
    store.commit(ws.id, "domain", DOMAIN_V1)
    store.close()
    with reopen(store) as again:
        assert again.get(ws.id).versions == {"domain": 1}
        assert again.schema_version() == SCHEMA_VERSION


def test_newer_schema_refused(store):
    sql(store, "UPDATE schema_version SET version = ?", (SCHEMA_VERSION + 1,))
    with pytest.raises(errors.ConfigError, match="newer"):
        reopen(store)


def test_busy_when_locked_by_another_connection(sqlite_store):
    """A writer in another process holding the lock: writes wait, then answer Busy; reads go on (WAL).
    (PostgreSQL: tests/workspaces/test_ws_postgres.py.)"""
    store = sqlite_store
    ws = store.create()
    store.commit(ws.id, "domain", "v1")
    impatient = reopen(store, busy_timeout_s=0.3)
    other = sqlite3.connect(store.db_path, isolation_level=None)
    try:
        other.execute("BEGIN IMMEDIATE")
        with pytest.raises(errors.Busy) as exc:
            impatient.commit(ws.id, "domain", "v2")
        assert exc.value.retryable
        assert impatient.artifact(ws.id, "domain").text == "v1"
        other.execute("ROLLBACK")
        assert impatient.commit(ws.id, "domain", "v2").version == 2
    finally:
        other.close()
        impatient.close()


def test_closed_store_raises(store):
    store.close()
    with pytest.raises(errors.TapasError):
        store.create()
    store.close()  # idempotent


# ---------------------------------------------------------------------------- CRUD


def test_create_get_list_delete(store):
    a = store.create("first")
    b = store.create()
    assert isinstance(a, WorkspaceInfo)
    assert a.title == "first" and b.title is None
    assert a.source is None and a.versions == {} and a.state_version == 0
    assert a.created_at.endswith("+00:00")
    assert a.id != b.id
    assert store.get(a.id) == a
    assert {w.id for w in store.list()} == {a.id, b.id}
    assert store.count() == 2
    store.commit(a.id, "goal", "problem.add_goal(x)")
    assert [w.id for w in store.list()][0] == a.id  # most recently updated first
    assert len(store.list(limit=1)) == 1
    assert [w.id for w in store.list(limit=1, offset=1)] == [b.id]
    store.delete(a.id)
    with pytest.raises(errors.NotFound):
        store.get(a.id)
    with pytest.raises(errors.NotFound):
        store.delete(a.id)
    assert [w.id for w in store.list()] == [b.id]


def test_delete_cascades(store):
    ws = store.create()
    store.commit(ws.id, "domain", DOMAIN_V1)
    store.record_build(ws.id, {"ok": True, "stage": "domain"}, {"domain": 1})
    store.record_plan(ws.id, {"status": "solved"}, {"domain": 1}, origin="code")
    store.log_call(ws.id, "solve", {"a": 1}, "ok", 0.1)
    store.delete(ws.id)
    for table in ("artifacts", "builds", "plans", "calls", "workspaces"):
        assert sql(store, f"SELECT COUNT(*) FROM {table}")[0][0] == 0, table


def test_ensure(store):
    info, created = store.ensure(None, title="new one")
    assert created and info.title == "new one"
    again, created2 = store.ensure(info.id)
    assert not created2 and again.id == info.id
    with pytest.raises(errors.NotFound):
        store.ensure(new_workspace_id())
    with pytest.raises(errors.InvalidInput):
        store.ensure("nope")


def test_update_title_source(store):
    ws = store.create("a", source="pddl")
    assert ws.source == "pddl"
    up = store.update(ws.id, title="b")
    assert up.title == "b" and up.source == "pddl"
    assert store.update(ws.id, source="code").source == "code"
    with pytest.raises(errors.InvalidInput):
        store.update(ws.id, source="python")
    with pytest.raises(errors.InvalidInput):
        store.create("x" * 201)


# ---------------------------------------------------------------------------- ids


def test_new_ids_format_and_unique():
    ids = {new_workspace_id() for _ in range(2000)}
    assert len(ids) == 2000
    for i in list(ids)[:50]:
        assert validate_workspace_id(i) == i
        assert len(i) == 19 and i.startswith("ws-")


BAD_IDS = [
    "../../etc",
    "../../etc/passwd",
    "%2e%2e",
    "%2e%2e%2fetc",
    "ws-aaaaaaaaaaaaaaa\x00",
    "ws-aaaaaaaa\x00aaaaaaa",
    "ws-aaaaaaaaaaaaaaaa\n",
    "ws-AAAAAAAAAAAAAAAA",
    "ws-aaaaaaaaaaaaaaa1",  # '1' is not base32
    "ws-aaaaaaaaaaaaaaaaa",
    "ws-aaaaaaaaaaaaaaa",
    "ws-ааааааааааааааaa",  # Cyrillic a
    "ws-aaaaaaaaaaaaaaa\u00e9",
    "ws-aaaaaaa/aaaaaaaa",
    " ws-aaaaaaaaaaaaaaaa",
    "",
    "ws-",
    "'; DROP TABLE workspaces; --",
    None,
    123,
    b"ws-aaaaaaaaaaaaaaaa",
]


@pytest.mark.parametrize("bad", BAD_IDS, ids=[repr(b)[:30] for b in BAD_IDS])
def test_invalid_ids_rejected(store, bad):
    ok = store.create()
    calls = [
        lambda: store.get(bad),
        lambda: store.delete(bad),
        lambda: store.commit(bad, "domain", "x"),
        lambda: store.artifact(bad, "domain"),
        lambda: store.history(bad),
        lambda: store.current_versions(bad),
        lambda: store.record_build(bad, {}),
        lambda: store.record_plan(bad, {}),
        lambda: store.latest_plan(bad),
        lambda: store.get_state(bad),
        lambda: store.set_state(bad, {}),
    ]
    if bad is not None:  # None means "new workspace" / "all workspaces" there
        calls += [lambda: store.ensure(bad), lambda: store.calls(bad)]
    for call in calls:
        with pytest.raises(errors.InvalidInput) as exc:
            call()
        assert exc.value.code == "invalid_input"
    assert store.count() == 1 and store.get(ok.id)  # nothing created or damaged


def test_unknown_id_not_found(store):
    ghost = new_workspace_id()
    for call in (
        lambda: store.get(ghost),
        lambda: store.commit(ghost, "domain", "x"),
        lambda: store.artifact(ghost, "domain"),
        lambda: store.history(ghost),
        lambda: store.current_versions(ghost),
        lambda: store.record_build(ghost, {"ok": True}),
        lambda: store.record_plan(ghost, {"status": "solved"}),
        lambda: store.latest_build(ghost),
        lambda: store.plans(ghost),
        lambda: store.get_state(ghost),
        lambda: store.set_state(ghost, {"a": 1}),
        lambda: store.calls(ghost),
    ):
        with pytest.raises(errors.NotFound) as exc:
            call()
        assert exc.value.code == "not_found"
        assert ghost in exc.value.message


# ---------------------------------------------------------------------------- artifacts


def test_versions_and_diffs(store):
    ws = store.create()
    v1 = store.commit(ws.id, "domain", DOMAIN_V1, author="domain_generator", reason="initial")
    assert isinstance(v1, ArtifactVersion)
    assert (v1.version, v1.diff, v1.unchanged) == (1, None, False)
    assert v1.sha256 == sha256_text(DOMAIN_V1) and v1.size == len(DOMAIN_V1.encode())
    v2 = store.commit(ws.id, "domain", DOMAIN_V2, author="debugger", reason="add clear")
    assert v2.version == 2
    assert v2.diff.startswith("--- domain v1\n+++ domain v2\n@@")
    assert '+clear = Fluent("clear", BoolType(), x=Block)\n' in v2.diff
    assert "\n-" not in v2.diff.split("@@", 2)[2]  # only an addition
    assert store.get(ws.id).source == "code"
    assert store.current_versions(ws.id) == {"domain": 2}

    cur = store.artifact(ws.id, "domain")
    assert cur.version == 2 and cur.text == DOMAIN_V2 and cur.author == "debugger" and cur.reason == "add clear"
    old = store.artifact(ws.id, "domain", 1)
    assert old.text == DOMAIN_V1
    assert store.artifact(ws.id, "domain", 3) is None
    assert store.artifact(ws.id, "goal") is None
    with pytest.raises(errors.InvalidInput):
        store.artifact(ws.id, "domain", 0)
    with pytest.raises(errors.InvalidInput):
        store.artifact(ws.id, "plan")

    store.commit(ws.id, "initial_state", "problem.add_object(Object('a', Block))\n")
    store.commit(ws.id, "goal", "problem.add_goal(on(a, a))\n")
    hist = store.history(ws.id)
    assert [(h.kind, h.version) for h in hist] == [("goal", 1), ("initial_state", 1), ("domain", 2), ("domain", 1)]
    assert all(h.text is None for h in hist)
    assert hist[2].diff == v2.diff
    dh = store.history(ws.id, "domain", include_text=True)
    assert [h.text for h in dh] == [DOMAIN_V2, DOMAIN_V1]
    assert [h.version for h in store.history(ws.id, "domain", limit=1)] == [2]
    assert store.current_versions(ws.id) == {"domain": 2, "initial_state": 1, "goal": 1}
    cur_all = store.current(ws.id)
    assert list(cur_all) == ["domain", "initial_state", "goal"]
    assert cur_all["domain"].text == DOMAIN_V2


def test_pddl_kinds_set_source(store):
    ws = store.create()
    v = store.commit(ws.id, "domain_pddl", "(define (domain d))")
    store.commit(ws.id, "problem_pddl", "(define (problem p) (:domain d))")
    assert v.version == 1
    info = store.get(ws.id)
    assert info.source == "pddl" and info.versions == {"domain_pddl": 1, "problem_pddl": 1}
    # a later code commit does not override an established source
    store.commit(ws.id, "domain", DOMAIN_V1)
    assert store.get(ws.id).source == "pddl"


def test_unchanged_commit(store):
    ws = store.create()
    v1 = store.commit(ws.id, "domain", DOMAIN_V1)
    updated = store.get(ws.id).updated_at
    same = store.commit(ws.id, "domain", DOMAIN_V1, author="debugger", reason="retry")
    assert same.unchanged is True
    assert same.version == 1 and same.sha256 == v1.sha256 and same.author == "client"
    assert store.current_versions(ws.id) == {"domain": 1}
    assert len(store.history(ws.id)) == 1
    assert store.get(ws.id).updated_at == updated
    # going back to an older text is a real change
    store.commit(ws.id, "domain", DOMAIN_V2)
    back = store.commit(ws.id, "domain", DOMAIN_V1)
    assert back.version == 3 and not back.unchanged and back.diff


def test_conflict(store):
    ws = store.create()
    store.commit(ws.id, "domain", DOMAIN_V1, base_version=0)
    with pytest.raises(errors.Conflict) as exc:
        store.commit(ws.id, "domain", DOMAIN_V2, base_version=0)
    assert "version 1" in exc.value.message
    assert exc.value.details["current_version"] == 1 and exc.value.retryable
    v2 = store.commit(ws.id, "domain", DOMAIN_V2, base_version=1)
    assert v2.version == 2
    with pytest.raises(errors.Conflict, match="at version 2"):
        store.commit(ws.id, "domain", DOMAIN_V1, base_version=1)
    with pytest.raises(errors.Conflict):  # stale base wins over "unchanged"
        store.commit(ws.id, "domain", DOMAIN_V2, base_version=1)
    assert store.current_versions(ws.id) == {"domain": 2}
    # other kinds are versioned independently
    assert store.commit(ws.id, "goal", "g", base_version=0).version == 1
    with pytest.raises(errors.InvalidInput):
        store.commit(ws.id, "goal", "g2", base_version=-1)


def test_commit_input_validation(store):
    ws = store.create()
    small = reopen(store, max_text_bytes=1000)
    try:
        small.commit(ws.id, "domain", "x" * 1000)
        with pytest.raises(errors.InvalidInput, match="too large"):
            small.commit(ws.id, "domain", "x" * 1001)
        with pytest.raises(errors.InvalidInput, match="too large"):
            small.commit(ws.id, "domain", "é" * 501)  # bytes, not characters
    finally:
        small.close()
    with pytest.raises(errors.InvalidInput, match="too large"):
        store.commit(ws.id, "domain", "x" * 2_000_001)
    for bad in (
        dict(kind="plan"),
        dict(kind=None),
        dict(text=None),
        dict(text=b"bytes"),
        dict(text="a\x00b"),
        dict(text="\ud800"),
        dict(author=""),
        dict(author="a b"),
        dict(author="x" * 65),
        dict(author=None),
        dict(reason="r" * 4001),
        dict(reason=None),
        dict(base_version="1"),
        dict(base_version=True),
    ):
        kw = dict(kind="domain", text="ok", author="client", reason="", base_version=None) | bad
        with pytest.raises(errors.InvalidInput):
            store.commit(ws.id, kw["kind"], kw["text"], kw["author"], kw["reason"], kw["base_version"])
    assert store.current_versions(ws.id) == {"domain": 1}


def test_unicode_text_roundtrip(store):
    ws = store.create("ünïcødé ✓")
    text = "# 🧱 blocks — ünïcode\nx = '日本語'\n"
    v = store.commit(ws.id, "domain", text)
    assert store.artifact(ws.id, "domain").text == text
    assert v.sha256 == sha256_text(text)
    assert store.get(ws.id).title == "ünïcødé ✓"


def test_large_text_diff(store):
    ws = store.create()
    big = "".join(f"line {i}\n" for i in range(100_000))
    store.commit(ws.id, "problem_pddl", big)
    v2 = store.commit(ws.id, "problem_pddl", big.replace("line 50000\n", "LINE 50000\n"))
    assert "-line 50000\n+LINE 50000\n" in v2.diff
    assert len(v2.diff) < 500


# ---------------------------------------------------------------------------- builds and plans


def test_builds(store):
    ws = store.create()
    assert store.latest_build(ws.id) is None
    store.commit(ws.id, "domain", DOMAIN_V1)
    b = ModelBuild(ok=True, stage="domain", domain_pddl="(define (domain blocks))")
    bid = store.record_build(ws.id, b, {"domain": 1})
    assert isinstance(bid, int)
    rec = store.latest_build(ws.id)
    assert rec.id == bid and rec.ok is True and rec.sources == {"domain": 1}
    assert ModelBuild.model_validate(rec.build) == b
    bid2 = store.record_build(ws.id, {"ok": False, "stage": "domain", "issues": []}, {"domain": 1})
    assert bid2 > bid
    assert store.latest_build(ws.id).ok is False
    assert [r.id for r in store.builds(ws.id)] == [bid2, bid]
    with pytest.raises(errors.InvalidInput, match="does not have"):
        store.record_build(ws.id, {"ok": True}, {"domain": 7})
    with pytest.raises(errors.InvalidInput):
        store.record_build(ws.id, {"ok": True}, {"plan": 1})
    with pytest.raises(errors.InvalidInput):
        store.record_build(ws.id, ["not", "a", "dict"])
    with pytest.raises(errors.InvalidInput):
        store.record_build(ws.id, {"x": object()})
    assert len(store.builds(ws.id)) == 2


def test_plans(store):
    ws = store.create()
    store.commit(ws.id, "domain_pddl", "(define (domain d))")
    store.commit(ws.id, "problem_pddl", "(define (problem p))")
    assert store.latest_plan(ws.id) is None
    res = SolveResult(status="solved", planner="fast-downward", plan=[PlanStep(index=0, action="pick", args=["a"])], length=1)
    src = {"domain_pddl": 1, "problem_pddl": 1}
    p1 = store.record_plan(ws.id, res, src, origin="pddl")
    p2 = store.record_plan(ws.id, {"status": "timeout"}, src, origin="pddl")
    latest = store.latest_plan(ws.id)
    assert latest.id == p2 and latest.status == "timeout" and latest.origin == "pddl"
    plans = store.plans(ws.id, limit=10)
    assert [p.id for p in plans] == [p2, p1]
    assert SolveResult.model_validate(plans[1].result) == res
    assert plans[1].sources == src
    assert len(store.plans(ws.id, limit=1)) == 1
    with pytest.raises(errors.InvalidInput):
        store.record_plan(ws.id, {"status": "solved"}, src, origin="llm")
    with pytest.raises(errors.InvalidInput):
        store.plans(ws.id, limit=0)


def test_json_cap(store):
    ws = store.create()
    small = reopen(store, max_json_bytes=1000)
    try:
        with pytest.raises(errors.InvalidInput, match="too large"):
            small.record_build(ws.id, {"stdout": "x" * 2000})
    finally:
        small.close()


# ---------------------------------------------------------------------------- call log


def test_call_log(store):
    ws = store.create()
    c1 = store.log_call(ws.id, "build_model", {"code": "x" * 10_000, "stage": "goal"}, "ok", 1.25)
    c2 = store.log_call(ws.id, "solve", {"planner": "auto"}, "timeout", 60.0)
    store.log_call(None, "list_workspaces", {}, "ok", 0.01)
    calls = store.calls(ws.id)
    assert [c.id for c in calls] == [c2, c1]
    assert calls[0].outcome == "timeout" and calls[0].elapsed_s == 60.0
    assert len(calls[1].args["code"]) < 400 and calls[1].args["stage"] == "goal"
    assert len(store.calls()) == 3
    assert len(store.calls(limit=1)) == 1


def test_call_log_caps_and_lenient_ids(store):
    huge = {f"k{i}": ["y" * 250] * 30 for i in range(200)}
    cid = store.log_call(None, "t", huge, "ok", 0)
    rec = store.calls(limit=1)[0]
    assert rec.id == cid
    import json

    assert len(json.dumps(rec.args)) <= 4096 + 100
    # malformed / unknown ids are logged without a workspace, never an error
    store.log_call("../../etc", "get", {"x": 1}, "invalid_input", 0.0)
    ghost = new_workspace_id()
    store.log_call(ghost, "get", {}, "not_found", 0.0)
    recs = store.calls(limit=2)
    assert recs[0].workspace_id is None and recs[0].args["_workspace"] == ghost
    assert recs[1].workspace_id is None and "../../etc" in recs[1].args["_workspace"]
    store.log_call(None, "t", {"s": "\ud800 lone", "o": object(), "f": float("nan")}, "ok", 0)
    assert store.calls(limit=1)[0].args["f"] == "nan"
    for bad in (dict(tool=""), dict(tool="a b"), dict(outcome=""), dict(elapsed_s=-1), dict(elapsed_s=float("inf"))):
        kw = dict(tool="t", outcome="ok", elapsed_s=0.0) | bad
        with pytest.raises(errors.InvalidInput):
            store.log_call(None, kw["tool"], {}, kw["outcome"], kw["elapsed_s"])


# ---------------------------------------------------------------------------- state


def test_state(store):
    ws = store.create()
    s0 = store.get_state(ws.id)
    assert s0.state == {} and s0.version == 0
    s1 = store.set_state(ws.id, {"pending_questions": ["which table?"]}, base_version=0)
    assert s1.version == 1
    assert store.get_state(ws.id).state == {"pending_questions": ["which table?"]}
    with pytest.raises(errors.Conflict, match="version 1"):
        store.set_state(ws.id, {"x": 1}, base_version=0)
    s2 = store.set_state(ws.id, {"x": 2})
    assert s2.version == 2 and store.get(ws.id).state_version == 2
    assert store.get_state(ws.id).state == {"x": 2}
    # room for suspended real-model conversations (several generations of code, each with its turns)
    big = {"frames": [{"messages": ["x" * 8_000] * 20}] * 6}  # ~1 MB
    assert store.set_state(ws.id, big).version == 3 and store.get_state(ws.id).state == big
    with pytest.raises(errors.InvalidInput, match="too large"):
        store.set_state(ws.id, {"x": "y" * 4_100_000})
    s2 = store.set_state(ws.id, {"x": 2})
    with pytest.raises(errors.InvalidInput):
        store.set_state(ws.id, "not a dict")
    assert store.get_state(ws.id).version == 4


# ---------------------------------------------------------------------------- atomicity


def test_failed_write_leaves_no_trace(store, monkeypatch):
    """An exception in the middle of a commit transaction rolls everything back."""
    ws = store.create()
    store.commit(ws.id, "domain", DOMAIN_V1)
    before = store.get(ws.id)

    import tapas_mcp.workspaces.artifacts as mod  # the commit's module

    calls = {"n": 0}
    real_now = mod._now

    def boom():
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("crash after the read, before the insert")
        return real_now()

    monkeypatch.setattr(mod, "_now", boom)
    with pytest.raises(RuntimeError):
        store.commit(ws.id, "domain", DOMAIN_V2)
    monkeypatch.setattr(mod, "_now", real_now)
    assert store.get(ws.id) == before
    assert store.commit(ws.id, "domain", DOMAIN_V2).version == 2
