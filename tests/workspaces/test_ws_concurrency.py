"""Workspace store under concurrency: threads, processes, and SIGKILL at random moments."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tapas_mcp import errors
from tapas_mcp.workspaces import WorkspaceStore, sha256_text
from tests.workspaces._backends import sql, target_of

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
WRITER = HERE / "_writer.py"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _rows(store: WorkspaceStore, ws: str) -> list[tuple[int, str, str]]:
    return [tuple(r) for r in sql(
        store, "SELECT version, sha256, text FROM artifacts WHERE workspace_id = ? AND kind = 'domain' ORDER BY version",
        (ws,), write=False)]


def _integrity(store: WorkspaceStore) -> str:
    """SQLite's integrity check of the file; PostgreSQL: its unique constraints hold (no version twice)."""
    if store.backend == "sqlite":
        return sql(store, "PRAGMA integrity_check", write=False)[0][0]
    dup = sql(store, "SELECT COUNT(*) FROM (SELECT workspace_id, kind, version FROM artifacts "
                     "GROUP BY workspace_id, kind, version HAVING COUNT(*) > 1) d", write=False)[0][0]
    return "ok" if dup == 0 else f"{dup} duplicated versions"


def _reported(out: Path) -> list[tuple[int, str]]:
    data = out.read_bytes().decode() if out.exists() else ""
    lines = data.split("\n")
    lines = lines[:-1]  # the last element is "" or a line cut by the kill
    result = []
    for line in lines:
        word, version, digest = line.split(" ")
        assert word == "committed"
        result.append((int(version), digest))
    return result


def test_threads_no_gaps_no_duplicates(store):
    ws = store.create("threads").id
    n_threads, per_thread = 8, 50
    got: list[list[int]] = [[] for _ in range(n_threads)]
    failures: list[BaseException] = []
    start = threading.Barrier(n_threads)

    def work(t: int) -> None:
        try:
            start.wait()
            for i in range(per_thread):
                v = store.commit(ws, "domain", f"thread {t} commit {i}\n", author="client", reason=f"t{t}")
                got[t].append(v.version)
                if i % 10 == 0:  # interleave reads with the writes
                    store.current_versions(ws)
                    store.history(ws, "domain", limit=5)
        except BaseException as exc:  # pragma: no cover - reported below
            failures.append(exc)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(n_threads)]
    t0 = time.monotonic()
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    elapsed = time.monotonic() - t0
    assert not failures, failures
    all_versions = sorted(v for vs in got for v in vs)
    total = n_threads * per_thread
    assert all_versions == list(range(1, total + 1))
    for vs in got:
        assert vs == sorted(vs)  # each thread sees its own commits in order
    rows = _rows(store, ws)
    assert [r[0] for r in rows] == list(range(1, total + 1))
    assert all(sha256_text(text) == digest for _, digest, text in rows)
    assert store.current_versions(ws) == {"domain": total}
    # every version's diff is against its real predecessor
    hist = {h.version: h for h in store.history(ws, "domain", include_text=True)}
    for v in range(2, total + 1):
        prev_line = hist[v - 1].text.rstrip("\n")
        assert f"-{prev_line}\n" in hist[v].diff, v
    print(f"{total} commits from {n_threads} threads in {elapsed:.2f}s")


def test_threads_optimistic_retries_lose_nothing(store):
    """Read-modify-write with base_version + retry on Conflict: a counter incremented 200 times."""
    ws = store.create("counter").id
    store.commit(ws, "goal", "0")
    conflicts = [0]
    lock = threading.Lock()

    def work() -> None:
        for _ in range(25):
            while True:
                cur = store.artifact(ws, "goal")
                try:
                    store.commit(ws, "goal", str(int(cur.text) + 1), base_version=cur.version)
                    break
                except errors.Conflict:
                    with lock:
                        conflicts[0] += 1

    threads = [threading.Thread(target=work) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    cur = store.artifact(ws, "goal")
    assert cur.text == "200" and cur.version == 201
    print(f"optimistic counter: 200 increments, {conflicts[0]} conflicts retried")


def test_state_optimistic_from_threads(store):
    ws = store.create().id

    def work() -> None:
        for _ in range(20):
            while True:
                st = store.get_state(ws)
                try:
                    store.set_state(ws, {"n": st.state.get("n", 0) + 1}, base_version=st.version)
                    break
                except errors.Conflict:
                    pass

    threads = [threading.Thread(target=work) for _ in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    st = store.get_state(ws)
    assert st.state == {"n": 120} and st.version == 120


def test_many_workspaces_from_threads(store):
    ids: list[str] = []
    lock = threading.Lock()

    def work() -> None:
        for _ in range(25):
            ws = store.create()
            store.commit(ws.id, "domain", "x")
            store.record_build(ws.id, {"ok": True}, {"domain": 1})
            store.log_call(ws.id, "create", {}, "ok", 0.0)
            with lock:
                ids.append(ws.id)

    threads = [threading.Thread(target=work) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    assert len(set(ids)) == 200 == store.count()


def test_two_processes(store, tmp_path):
    ws = store.create("two processes").id
    n = 100
    outs = [tmp_path / f"out{i}.txt" for i in range(2)]
    procs = [
        subprocess.Popen([sys.executable, str(WRITER), target_of(store), ws, str(out), str(n), "500"], env=_env())
        for out in outs
    ]
    # this (third) process writes too, to a different kind of the same workspace
    for i in range(50):
        store.commit(ws, "goal", f"goal {i}")
    for p in procs:
        assert p.wait(120) == 0
    reported = [_reported(out) for out in outs]
    versions = sorted(v for rep in reported for v, _ in rep)
    assert versions == list(range(1, 2 * n + 1))  # disjoint and contiguous: no lost or duplicated write
    rows = {v: d for v, d, _ in _rows(store, ws)}
    for rep in reported:
        for v, d in rep:
            assert rows[v] == d
    assert store.current_versions(ws) == {"domain": 2 * n, "goal": 50}
    assert _integrity(store) == "ok"


@pytest.mark.slow
def test_kill_9_never_loses_or_corrupts(store, tmp_path):
    """SIGKILL a committing process at random moments; every reported commit must survive intact."""
    ws = store.create("kill -9").id
    store.close()
    db = target_of(store)
    out = tmp_path / "committed.txt"
    rng = random.Random(int.from_bytes(os.urandom(4), "big"))
    cycles, budget_s = 15, 25.0
    t_start = time.monotonic()
    killed = 0
    kills_mid_run = 0
    for cycle in range(cycles):
        if time.monotonic() - t_start > budget_s:
            break
        before = len(_reported(out))
        proc = subprocess.Popen(
            [sys.executable, str(WRITER), str(db), ws, str(out), "0", str(rng.choice([200, 20_000, 200_000]))],
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        watchdog = threading.Timer(15.0, proc.kill)  # never hang on a stuck child
        watchdog.start()
        if rng.random() < 0.2:
            # sometimes kill early: while it imports, opens the DB or runs WAL recovery
            time.sleep(rng.uniform(0.0, 0.3))
        else:
            assert proc.stdout.readline() == b"ready\n"
            time.sleep(rng.uniform(0.0, 0.6))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            killed += 1
        proc.wait(10)
        watchdog.cancel()
        err = proc.stderr.read().decode(errors="replace")
        proc.stdout.close()
        proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL, err
        if len(_reported(out)) > before:
            kills_mid_run += 1
    elapsed = time.monotonic() - t_start

    with WorkspaceStore(db) as checker:
        assert _integrity(checker) == "ok"
        rows = _rows(checker, ws)
    reported = _reported(out)
    versions = [r[0] for r in rows]
    assert versions == list(range(1, len(rows) + 1)), "versions must be contiguous"
    by_version = {v: (d, text) for v, d, text in rows}
    for v, d in reported:
        assert v in by_version, f"reported version {v} lost"
        assert by_version[v][0] == d, f"version {v} has a different sha256"
    for v, (d, text) in by_version.items():
        assert sha256_text(text) == d, f"version {v} text does not match its sha256"
    # reported versions are strictly increasing; at most one unreported commit per kill
    assert [v for v, _ in reported] == sorted({v for v, _ in reported})
    assert len(rows) - len(reported) <= killed
    assert len(reported) > 0 and kills_mid_run >= 1
    with WorkspaceStore(db) as again:  # reopens cleanly and keeps working
        assert again.current_versions(ws) == {"domain": len(rows)}
        nxt = again.commit(ws, "domain", "after the storm")
        assert nxt.version == len(rows) + 1
    print(
        f"kill -9: {killed} kills ({kills_mid_run} while committing) in {elapsed:.1f}s, {len(reported)} reported commits, "
        f"{len(rows)} in the DB, integrity ok"
    )


def test_from_anyio_worker_threads(store):
    """The server calls the store via anyio.to_thread: many concurrent calls, one workspace."""
    anyio = pytest.importorskip("anyio")
    ws = store.create().id

    async def main() -> list[int]:
        results: list[int] = []

        async def one(i: int) -> None:
            v = await anyio.to_thread.run_sync(store.commit, ws, "initial_state", f"state {i}")
            results.append(v.version)

        async with anyio.create_task_group() as tg:
            for i in range(60):
                tg.start_soon(one, i)
        return results

    versions = anyio.run(main)
    assert sorted(versions) == list(range(1, 61))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_forked_child_uses_fresh_connections(store):
    ws = store.create().id
    store.commit(ws, "domain", "parent 1")
    pid = os.fork()
    if pid == 0:  # child: must not reuse the parent's pooled connections
        code = 1
        try:
            code = 0 if store.commit(ws, "domain", "child").version == 2 else 1
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert store.commit(ws, "domain", "parent 3").version == 3
    assert store.artifact(ws, "domain", 2).text == "child"
