"""``tapas-mcp gc``: expiry of idle workspaces from the command line (a real subprocess on a real
database whose timestamps were moved into the past)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

from tapas_mcp.workspaces import WorkspaceStore

REPO = Path(__file__).resolve().parents[1]


def _gc(home: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "tapas_mcp", "gc", "--home", str(home), *args], env=env,
                          capture_output=True, text=True, timeout=120, check=False)


def _age(db: Path, ws: str, days: int) -> None:
    conn = sqlite3.connect(db)
    conn.execute("UPDATE workspaces SET updated_at = datetime('now', ?) || '+00:00' WHERE id = ?", (f"-{days} days", ws))
    conn.commit()
    conn.close()


def test_gc_deletes_idle_workspaces_without_versions_unless_told(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    db = home / "workspaces.sqlite3"
    with WorkspaceStore(db) as store:
        old_empty = store.create("abandoned").id
        old_kept = store.create("old work").id
        store.commit(old_kept, "domain_pddl", "(define (domain d))")
        fresh = store.create("fresh").id
    _age(db, old_empty, 10)
    _age(db, old_kept, 10)
    board = home / "storyboards" / old_empty
    board.mkdir(parents=True)
    (board / "storyboard.png").write_bytes(b"\x89PNG\r\n\x1a\n")

    dry = _gc(home, "--older-than", "7d", "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert old_empty in dry.stdout and "would_delete" in dry.stdout and old_kept not in dry.stdout
    assert "1 workspace(s) would be deleted" in dry.stderr
    with WorkspaceStore(db) as store:
        assert store.exists(old_empty) and board.exists()

    done = _gc(home, "--older-than", "7d")
    assert done.returncode == 0, done.stderr
    assert f"deleted      {old_empty}" in done.stdout and "'abandoned'" in done.stdout
    with WorkspaceStore(db) as store:
        assert not store.exists(old_empty) and store.exists(old_kept) and store.exists(fresh)
    assert not board.exists()

    everything = _gc(home, "--older-than", "1w", "--include-accepted", "--json")
    assert everything.returncode == 0, everything.stderr
    report = json.loads(everything.stdout)
    assert [(e["id"], e["result"], e["versions"]) for e in report["entries"]] == [
        (old_kept, "deleted", {"domain_pddl": 1})]
    with WorkspaceStore(db) as store:
        assert [w.id for w in store.list()] == [fresh]


def test_gc_refuses_a_bad_duration_and_creates_nothing(tmp_path):
    home = tmp_path / "home"
    for bad in ("7", "7 days", "-1d", "soon"):
        res = _gc(home, f"--older-than={bad}")
        assert res.returncode == 2 and "invalid duration" in res.stderr and "Traceback" not in res.stderr, bad
    missing = _gc(home, "--older-than", "1d")
    assert missing.returncode == 0 and "nothing to do" in missing.stderr
    assert not (home / "workspaces.sqlite3").exists()
    assert _gc(home).returncode == 2  # --older-than is required
