"""The PostgreSQL backend's own guarantees: racing commits on one base (two pools) end as one version
and one conflict, a held write lock answers Busy, two processes on an empty schema migrate it once,
and bad, unknown or unreachable URLs are structured errors (those need no server)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from tapas_mcp import errors
from tapas_mcp.config import load_settings
from tapas_mcp.workspaces import SCHEMA_VERSION, WorkspaceStore
from tests.workspaces._backends import columns, reopen, sql

REPO = Path(__file__).resolve().parents[2]


def test_two_pools_racing_on_one_base_version_make_one_commit_and_one_conflict(pg_url):
    """20 rounds: two store objects (two connection pools, as two replicas have) commit on the same
    base version at the same moment; each round exactly one wins, the other gets `conflict` naming
    the current version, and the winner's text is what is stored (no lost update)."""
    a, b = WorkspaceStore(pg_url), WorkspaceStore(pg_url)
    try:
        ws = a.create("race").id
        a.commit(ws, "domain", "v1")
        for rnd in range(20):
            base = a.artifact(ws, "domain").version
            barrier, out = threading.Barrier(2), [None, None]

            def go(i: int, s: WorkspaceStore) -> None:
                barrier.wait()
                try:
                    out[i] = s.commit(ws, "domain", f"round {rnd} by {i}", base_version=base)
                except errors.Conflict as exc:
                    out[i] = exc

            threads = [threading.Thread(target=go, args=(i, s)) for i, s in enumerate((a, b))]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            won = [o for o in out if not isinstance(o, Exception)]
            lost = [o for o in out if isinstance(o, errors.Conflict)]
            assert len(won) == 1 and len(lost) == 1, out
            assert won[0].version == base + 1 and lost[0].details["current_version"] == base + 1
            assert b.artifact(ws, "domain").text == won[0].text
        assert [h.version for h in a.history(ws, "domain")] == list(range(21, 0, -1))
    finally:
        a.close()
        b.close()


def test_a_held_write_lock_answers_busy_and_reads_go_on(pg_url):
    import psycopg

    s = WorkspaceStore(pg_url, busy_timeout_s=0.5)
    other = psycopg.connect(pg_url, autocommit=True)
    try:
        ws = s.create().id
        s.commit(ws, "domain", "v1")
        other.execute("BEGIN")
        other.execute("SELECT pg_advisory_xact_lock(hashtext(current_schema()), 7411024)")  # another writer
        started = time.monotonic()
        with pytest.raises(errors.Busy) as exc:
            s.commit(ws, "domain", "v2")
        assert exc.value.retryable and 0.4 < time.monotonic() - started < 10
        assert s.artifact(ws, "domain").text == "v1"  # reads do not wait for writers
        other.execute("ROLLBACK")
        assert s.commit(ws, "domain", "v2").version == 2
    finally:
        other.close()
        s.close()


def test_two_processes_starting_on_an_empty_schema_migrate_it_once(pg_url, tmp_path):
    """Four processes open the store on an empty schema at the same instant: all succeed, and the
    migrations ran once (one 'migrated to schema N' log line per version across all of them)."""
    go = tmp_path / "go"
    script = textwrap.dedent(f"""
        import logging, os, sys, time
        sys.path.insert(0, {str(REPO)!r})
        logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
        while not os.path.exists({str(go)!r}):
            time.sleep(0.002)
        from tapas_mcp.workspaces import WorkspaceStore
        s = WorkspaceStore(sys.argv[1])
        s.create("from " + str(os.getpid()))
        print("ok", s.schema_version(), flush=True)
        s.close()
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script, pg_url], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(4)]
    time.sleep(1.5)  # all imported and polling
    go.write_text("go")
    results = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [e for _, e in results]
    assert [o.strip() for o, _ in results] == [f"ok {SCHEMA_VERSION}"] * 4
    migrated = [line for _, e in results for line in e.splitlines() if "migrated to schema" in line]
    assert sorted(line.rsplit(" ", 1)[1] for line in migrated) == [str(v) for v in range(1, SCHEMA_VERSION + 1)]
    with WorkspaceStore(pg_url) as s:
        assert s.count() == 4 and sql(s, "SELECT version FROM schema_version", write=False) == [(SCHEMA_VERSION,)]
        assert {"workspaces", "artifacts", "shared_domains", "leases", "calls"} <= set(columns(s))


def test_postgres_types_keep_values_and_sort_like_sqlite(store):
    """Floats of the call log keep double precision; names sort bytewise (COLLATE "C") on both."""
    ws = store.create().id
    store.log_call(ws, "solve", {}, "ok", 0.123456789012345)
    assert store.calls(ws)[0].elapsed_s == 0.123456789012345
    names = ["b-x", "a_y", "a0", "a-z", "a"]
    for name in names:
        store.add_domain_version(name, "domain", "x", author="c")
    assert [d.name for d in store.domains()] == sorted(names) == ["a", "a-z", "a0", "a_y", "b-x"]


def test_settings_db_url_opens_postgres(pg_url, tapas_home):
    settings = load_settings(env={"TAPAS_HOME": str(tapas_home), "TAPAS_DB_URL": pg_url})
    with WorkspaceStore.from_settings(settings) as s:
        assert s.backend == "postgresql" and s.db_path is None and "***" in s.where
        assert s.max_code_bytes == settings.max_code_bytes
        ws = s.create().id
        with reopen(s) as again:
            assert again.exists(ws)
    assert not settings.db_path.exists()  # no SQLite file was made


# ---------------------------------------------------------------------------- no server needed


def test_bad_unknown_and_unreachable_urls_are_structured_errors():
    pytest.importorskip("psycopg")
    with pytest.raises(errors.ConfigError, match="unsupported workspace database URL scheme 'mysql'"):
        WorkspaceStore("mysql://u:p@localhost/db")
    for bad in ("postgresql://u:secret@localhost:notaport/db", "postgresql://u:secret@[bad/db",
                "postgresql://u:secret@h/db?nonsense=1"):
        with pytest.raises(errors.ConfigError, match="malformed PostgreSQL URL") as exc:
            WorkspaceStore(bad)
        assert "secret" not in exc.value.message and "u:***@" in exc.value.message
    started = time.monotonic()
    with pytest.raises(errors.TapasError) as exc:  # nothing listens on port 1
        WorkspaceStore("postgresql://u:secret@127.0.0.1:1/db?connect_timeout=2", busy_timeout_s=3)
    assert exc.value.code == "storage_error" and "cannot reach the workspace database" in exc.value.message
    assert "secret" not in exc.value.message and "***" in exc.value.message
    assert time.monotonic() - started < 30


def test_a_bad_db_url_setting_is_refused_without_showing_it():
    with pytest.raises(errors.ConfigError) as exc:
        load_settings(env={"TAPAS_DB_URL": "mysql://u:secret@h/d"})
    assert "postgresql://" in exc.value.message and "secret" not in exc.value.message


def test_postgres_is_never_silently_skipped_under_ci():
    """The fixture's rule, checked in a child pytest: CI set and no URL -> the postgres run fails."""
    test = REPO / "tests" / "workspaces" / "test_ws_store.py"
    env = {k: v for k, v in os.environ.items() if k != "TAPAS_TEST_PG_URL"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"{test}::test_state"]
    ci = subprocess.run(args, env={**env, "CI": "true"}, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert ci.returncode == 1 and "1 passed, 1 error" in ci.stdout, ci.stdout[-2000:]
    assert "TAPAS_TEST_PG_URL is unset under CI" in ci.stdout
    dev = subprocess.run(args, env={k: v for k, v in env.items() if k != "CI"}, capture_output=True, text=True,
                         timeout=300, cwd=REPO)
    assert dev.returncode == 0 and "1 passed, 1 skipped" in dev.stdout, dev.stdout[-2000:]


def test_connections_the_server_closed_are_replaced_without_an_error(pg_url):
    """A restart of PostgreSQL (here: every session of the store terminated) leaves dead connections
    in the pool; the next calls open fresh ones instead of failing."""
    import psycopg

    s = WorkspaceStore(pg_url, max_idle_connections=3)
    try:
        ws = s.create().id
        threads = [threading.Thread(target=s.commit, args=(ws, "goal", f"g{i}")) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        with psycopg.connect(pg_url, autocommit=True) as admin:
            killed = admin.execute("SELECT COUNT(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE "
                                   "datname = current_database() AND pid <> pg_backend_pid() AND "
                                   "application_name = ''").fetchone()[0]
        assert killed >= 1
        for i in range(5):
            assert s.commit(ws, "domain", f"after {i}").version == i + 1
        assert s.get(ws).versions["domain"] == 5
    finally:
        s.close()
