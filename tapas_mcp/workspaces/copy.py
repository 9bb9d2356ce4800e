"""Copy a whole workspace store into another one (``tapas-mcp db migrate``), verified.

Every table of the schema (workspaces, artifacts with their versions and diffs, builds, plans, the
call log, leases, deleted ids, shared domains and the workspaces' links to them, world leases;
the owner of every workspace, call-log line and domain version) is read in one
snapshot of the source and written in ONE transaction of the target; before that transaction
commits, each table's row count and the SHA-256 of its rows (in key order) are compared between the
two: any difference rolls the whole copy back. Ids are kept, and the target's id sequences are moved
past them, so references, call-log lines and ``plan`` ids mean the same afterwards.

A target that already holds data is refused (:class:`~tapas_mcp.errors.Conflict`) unless
``force=True``, which empties it first in the same transaction (so a failed forced copy leaves the
target as it was). The source is opened as a store, which migrates an older SQLite file to the
current schema first (as any TAPAS-MCP start would); a target at a newer schema is refused
(:class:`~tapas_mcp.errors.ConfigError`).
"""

from __future__ import annotations

import hashlib
import json
import time
from typing import Any

from tapas_mcp.errors import Conflict, TapasError
from tapas_mcp.workspaces.store import WorkspaceStore

__all__ = ["TABLES", "copy_store", "table_digests"]

#: every table of the schema, parents first, with the column its rows are ordered by
TABLES: tuple[tuple[str, str], ...] = (
    ("workspaces", "id"), ("artifacts", "id"), ("builds", "id"), ("plans", "id"), ("calls", "id"),
    ("leases", "id"), ("deleted_workspaces", "id_sha256"), ("shared_domains", "id"),
    ("workspace_domains", "workspace_id"), ("world_leases", "world"),
)
#: the tables whose ``id`` is generated (an identity column on PostgreSQL)
_ID_TABLES = frozenset(t for t, key in TABLES if key == "id") - {"workspaces"}
_BATCH = 500


def _columns(store: WorkspaceStore, conn: Any, table: str) -> list[str]:
    """The columns of ``table`` as the migrations wrote them (without PostgreSQL's ``seq``)."""
    if store.backend == "sqlite":
        return [r[1] for r in conn.execute(f"PRAGMA table_info({table})").fetchall()]
    rows = conn.execute("SELECT column_name FROM information_schema.columns WHERE table_schema = current_schema() "
                        "AND table_name = ? ORDER BY ordinal_position", (table,)).fetchall()
    return [r[0] for r in rows if r[0] != "seq"]


def _digest(conn: Any, table: str, cols: list[str], key: str) -> tuple[int, str]:
    """``(rows, sha256)`` of ``table``'s ``cols`` in ``key`` order (values as JSON, row by row)."""
    h, n = hashlib.sha256(), 0
    cur = conn.execute(f"SELECT {', '.join(cols)} FROM {table} ORDER BY {key}")
    while batch := cur.fetchmany(_BATCH):
        for row in batch:
            h.update(json.dumps(list(row), ensure_ascii=False, separators=(",", ":")).encode("utf-8") + b"\n")
            n += 1
    return n, h.hexdigest()


def table_digests(store: WorkspaceStore) -> dict[str, dict[str, Any]]:
    """``{table: {"rows": n, "sha256": h}}`` of a store, read in one snapshot."""
    with store._tx(write=False) as conn:
        out = {}
        for table, key in TABLES:
            n, digest = _digest(conn, table, _columns(store, conn, table), key)
            out[table] = {"rows": n, "sha256": digest}
        return out


def copy_store(source: WorkspaceStore, target: WorkspaceStore, *, force: bool = False) -> dict[str, Any]:
    """Copy every row of ``source`` into ``target`` (see the module docstring); returns the report:
    ``{"tables": {table: {"rows", "sha256"}}, "elapsed_s", "from", "to", "replaced": bool}``."""
    started = time.monotonic()
    report: dict[str, Any] = {"from": source.where, "to": target.where, "tables": {}, "replaced": False}
    with source._tx(write=False) as src, target._tx(write=True) as dst:
        held = {t: dst.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t, _ in TABLES}
        if any(held.values()):
            if not force:
                raise Conflict(
                    f"the target {target.where} already holds data "
                    f"({', '.join(f'{t}: {n}' for t, n in held.items() if n)}); nothing was copied",
                    hint="copy into an empty database, or pass --force to replace what it holds",
                    details={"target": target.where, "rows": {t: n for t, n in held.items() if n}})
            for table, _ in reversed(TABLES):
                dst.execute(f"DELETE FROM {table}")
            report["replaced"] = True
        for table, key in TABLES:
            cols = _columns(source, src, table)
            if _columns(target, dst, table) != cols:
                raise TapasError(f"table {table} differs between source and target: {cols} vs "
                                 f"{_columns(target, dst, table)}", code="storage_error")
            insert = f"INSERT INTO {table}({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})"
            cur = src.execute(f"SELECT {', '.join(cols)} FROM {table} ORDER BY {key}")
            while batch := cur.fetchmany(_BATCH):
                dst.executemany(insert, [tuple(r) for r in batch])
            if table in _ID_TABLES:
                target._db.ids_follow(dst, table)
        for table, key in TABLES:  # verified before the target's transaction commits
            cols = _columns(source, src, table)
            want, got = _digest(src, table, cols, key), _digest(dst, table, cols, key)
            if want != got:
                raise TapasError(
                    f"verification failed for table {table}: source {want[0]} rows (sha256 {want[1][:12]}), "
                    f"target {got[0]} rows (sha256 {got[1][:12]}); the copy was rolled back",
                    code="storage_error", details={"table": table})
            report["tables"][table] = {"rows": want[0], "sha256": want[1]}
    report["elapsed_s"] = round(time.monotonic() - started, 3)
    return report
