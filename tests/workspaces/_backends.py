"""Helpers of the two-backend store suite (see conftest.py): open the same database again, run SQL
on it whichever backend it is."""

from __future__ import annotations

from typing import Any

from tapas_mcp.workspaces import WorkspaceStore


def target_of(store: WorkspaceStore) -> str:
    """What opens the same database again (the SQLite path or the PostgreSQL URL)."""
    return getattr(store._db, "url", None) or str(store.db_path)


def reopen(store: WorkspaceStore, **kwargs: Any) -> WorkspaceStore:
    """A second store (its own connections) on the same database."""
    return WorkspaceStore(target_of(store), **kwargs)


def sql(store: WorkspaceStore, query: str, params: tuple = (), *, write: bool = True) -> Any:
    """Run one statement (``?`` placeholders) in its own transaction: the rows, or the row count."""
    with store._tx(write=write) as conn:
        cur = conn.execute(query, params)
        return cur.rowcount if cur.description is None else cur.fetchall()


def back_to_schema_3(store: WorkspaceStore) -> None:
    """Turn a fresh database back into schema 3 (before owners and world leases)."""
    for stmt in ("DROP TABLE world_leases", "DROP INDEX workspaces_owner", "ALTER TABLE workspaces DROP COLUMN owner",
                 "ALTER TABLE calls DROP COLUMN owner", "ALTER TABLE deleted_workspaces DROP COLUMN owner",
                 "ALTER TABLE shared_domains DROP COLUMN owner", "UPDATE schema_version SET version = 3"):
        sql(store, stmt)


def columns(store: WorkspaceStore) -> dict[str, list[str]]:
    """``{table: [column, ...]}`` of the store's schema."""
    if store.backend == "sqlite":
        tables = [r[0] for r in sql(store, "SELECT name FROM sqlite_master WHERE type = 'table'", write=False)]
        return {t: [r[1] for r in sql(store, f"PRAGMA table_info({t})", write=False)] for t in tables}
    out: dict[str, list[str]] = {}
    for table, column in sql(store, "SELECT table_name, column_name FROM information_schema.columns WHERE "
                                    "table_schema = current_schema() ORDER BY table_name, ordinal_position",
                             write=False):
        out.setdefault(table, []).append(column)
    return out


def rows_naming(store: WorkspaceStore, ws: str) -> dict[str, int]:
    """Rows in every table whose any column mentions ``ws`` (text search)."""
    out = {}
    for table, cols in columns(store).items():
        cond = " OR ".join(f"CAST({c} AS TEXT) LIKE ?" for c in cols)
        out[table] = sql(store, f"SELECT COUNT(*) FROM {table} WHERE {cond}", tuple([f"%{ws}%"] * len(cols)),
                         write=False)[0][0]
    return out


def driver_error(store: WorkspaceStore) -> Exception:
    """An I/O-like error of the store's database driver (what a failing disk or network raises)."""
    if store.backend == "sqlite":
        import sqlite3

        return sqlite3.OperationalError("disk I/O error")
    import psycopg

    return psycopg.OperationalError("server closed the connection unexpectedly")
