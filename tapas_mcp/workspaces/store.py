"""Persistent workspace store: SQLite (the embedded default, standard library ``sqlite3``) or
PostgreSQL (``db_url``; :mod:`tapas_mcp.workspaces.postgres`), behind one API.

One *workspace* holds one planning task: versioned artifacts (UP code parts and PDDL texts), the
builds and plans computed from them, a tool-call log and a small JSON state for later layers.

Durability and concurrency
--------------------------
* WAL journal, ``synchronous=FULL`` (a committed transaction survives a crash or power loss),
  foreign keys on, ``busy_timeout`` so concurrent writers wait instead of failing.
* Every write is exactly one ``BEGIN IMMEDIATE`` transaction (on PostgreSQL: ``BEGIN`` and the
  schema's advisory lock, :mod:`tapas_mcp.workspaces.backend`): the write lock is taken *before*
  the current version is read, so two threads or two processes can never allocate the same
  version or lose a write; a crash (even ``kill -9``) leaves either the old or the new state.
* Connections are pooled: a thread borrows one for a single operation and returns it, so the
  store is safe to call from any thread (e.g. ``anyio.to_thread``).  In-process writers are
  additionally serialised by a lock (fast hand-off instead of SQLite's sleeping busy handler);
  writers in other processes are serialised by SQLite's file locks.
* The schema is versioned (table ``schema_version``); :data:`MIGRATIONS` is applied in order at
  open time, inside one transaction.  A database written by a newer schema is refused.

Lifecycle
---------
* :meth:`WorkspaceStore.create_with` creates a workspace together with its first versions (one
  transaction): a submission that is refused never leaves an empty workspace behind.
* :meth:`WorkspaceStore.delete` removes a workspace and every row keyed by it (artifacts, builds,
  plans, leases, the call log including lines that name it only in their arguments, its state) in
  one transaction; it refuses while a live :meth:`WorkspaceStore.lease` is held (a running
  execute_plan, in any process sharing the database).  Only the SHA-256 of a deleted id is kept
  (table ``deleted_workspaces``): a call still running on it is logged without the id, and a
  later call on it hears "was deleted" instead of "does not exist".  :meth:`WorkspaceStore.idle` lists the
  candidates of ``tapas-mcp gc``.

Input checking
--------------
Workspace ids are validated strictly (``^ws-[a-z2-7]{16}$``) before they reach SQL or any path:
malformed ids raise :class:`~tapas_mcp.errors.InvalidInput`, unknown ones
:class:`~tapas_mcp.errors.NotFound`.  Texts, reasons, JSON payloads and limits are size-capped
(:class:`~tapas_mcp.errors.InvalidInput`).  The checks the shared domains use too live in
:mod:`tapas_mcp.workspaces.checks`.
"""

from __future__ import annotations

import copy
import logging
import os
import secrets
import socket
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tapas_mcp.config import DEFAULT_OWNER
from tapas_mcp.errors import Busy, ConfigError, Conflict, InvalidInput, NotFound, TapasError
from tapas_mcp.workspaces.artifacts import Artifacts
from tapas_mcp.workspaces.backend import Backend, SqliteBackend
from tapas_mcp.workspaces.checks import (
    WORKSPACE_ID_RE,
    _check_int,
    _check_text,
    _now,
    sha256_text,
    unified_diff,
    validate_workspace_id,
)
from tapas_mcp.workspaces.domains import SharedDomains
from tapas_mcp.workspaces.leases import LEASE_MAX_AGE_S, WORLD_LEASE_MAX_AGE_S, WORLD_LEASE_RENEW_S, Leases
from tapas_mcp.workspaces.models import WorkspaceInfo
from tapas_mcp.workspaces.records import Records
from tapas_mcp.workspaces.schema import (
    DEFAULT_MAX_ARGS_BYTES,
    DEFAULT_MAX_JSON_BYTES,
    DEFAULT_MAX_STATE_BYTES,
    DEFAULT_MAX_TEXT_BYTES,
    MAX_LIMIT,
    MAX_TITLE_CHARS,
    MIGRATIONS,
    SCHEMA_VERSION,
    new_workspace_id,
    open_backend,
    validate_kind,
    validate_owner,
)

__all__ = [
    "WorkspaceStore",
    "SCHEMA_VERSION",
    "MIGRATIONS",
    "WORKSPACE_ID_RE",
    "new_workspace_id",
    "validate_workspace_id",
    "validate_owner",
    "DEFAULT_OWNER",
    "validate_kind",
    "unified_diff",
    "sha256_text",
    "open_backend",
    "LEASE_MAX_AGE_S",
    "WORLD_LEASE_MAX_AGE_S",
    "WORLD_LEASE_RENEW_S",
]

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------
# the store


class WorkspaceStore(Artifacts, Records, Leases, SharedDomains):
    """Thread- and process-safe store of workspaces (and of the shared domains, see
    :mod:`tapas_mcp.workspaces.domains`) on SQLite or PostgreSQL (:mod:`tapas_mcp.workspaces.backend`).

    Its parts: the schema and shared checks (:mod:`~tapas_mcp.workspaces.schema`), connections,
    transactions, migrations, the owner check and the workspaces themselves (here), artifacts and
    versions (:mod:`~tapas_mcp.workspaces.artifacts`), builds, plans, the call log and the state
    (:mod:`~tapas_mcp.workspaces.records`), leases (:mod:`~tapas_mcp.workspaces.leases`).

    ``WorkspaceStore(settings.db_path)``, ``WorkspaceStore("postgresql://…")`` or
    :meth:`from_settings` (``db_url`` when set, else ``db_path``).  Methods take and return
    plain values / pydantic models from :mod:`tapas_mcp.workspaces.models`; errors are
    :mod:`tapas_mcp.errors` exceptions (InvalidInput, NotFound, Conflict, Busy).
    """

    def __init__(
        self,
        target: str | os.PathLike[str],
        *,
        max_text_bytes: int = DEFAULT_MAX_TEXT_BYTES,
        max_code_bytes: int | None = None,
        max_json_bytes: int = DEFAULT_MAX_JSON_BYTES,
        max_state_bytes: int = DEFAULT_MAX_STATE_BYTES,
        max_args_bytes: int = DEFAULT_MAX_ARGS_BYTES,
        busy_timeout_s: float = 30.0,
        max_idle_connections: int = 8,
        owner: str = DEFAULT_OWNER,
    ) -> None:
        #: whose workspaces this store sees (:meth:`for_owner` gives another owner's view)
        self.owner = validate_owner(owner)
        self.max_text_bytes = max_text_bytes
        #: cap for the UP code kinds (domain, initial_state, goal); PDDL kinds use max_text_bytes
        self.max_code_bytes = max_text_bytes if max_code_bytes is None else max_code_bytes
        self.max_json_bytes = max_json_bytes
        self.max_state_bytes = max_state_bytes
        self.max_args_bytes = max_args_bytes
        self.busy_timeout_s = busy_timeout_s
        self._db: Backend = open_backend(target, busy_timeout_s=busy_timeout_s, max_idle=max_idle_connections)
        #: the SQLite file (None on PostgreSQL)
        self.db_path: Path | None = self._db.path if isinstance(self._db, SqliteBackend) else None
        self._write_lock = threading.Lock()
        self._pid = os.getpid()
        #: this store's identity as a world-lease holder (two runtimes in one process differ)
        self.replica = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"
        self._views: dict[str, WorkspaceStore] = {}
        try:
            self._migrate()
        except BaseException:
            self._db.close()
            raise

    @classmethod
    def from_settings(cls, settings: Any, **kwargs: Any) -> "WorkspaceStore":
        """Open the store at ``settings.db_url`` (PostgreSQL) when set, else at ``settings.db_path``
        (SQLite), with the text caps ``settings.max_pddl_bytes`` (PDDL kinds) and
        ``settings.max_code_bytes`` (UP code kinds)."""
        kwargs.setdefault("max_text_bytes", getattr(settings, "max_pddl_bytes", DEFAULT_MAX_TEXT_BYTES))
        kwargs.setdefault("max_code_bytes", getattr(settings, "max_code_bytes", None))
        return cls(getattr(settings, "db_url", None) or settings.db_path, **kwargs)

    def for_owner(self, owner: str) -> "WorkspaceStore":
        """The view of this store that sees only ``owner``'s workspaces (same database, connections
        and write lock; cached per owner). Another owner's workspace id answers as an unknown id
        (``not_found``); shared domains stay shared by every owner."""
        validate_owner(owner)
        if owner == self.owner:
            return self
        view = self._views.get(owner)
        if view is None:
            view = copy.copy(self)  # shares self._views: one cache for the root and its views
            view.owner = owner
            self._views[owner] = view
        return view

    @property
    def backend(self) -> str:
        """``sqlite`` or ``postgresql``."""
        return self._db.kind

    @property
    def where(self) -> str:
        """The SQLite path or the PostgreSQL URL (password hidden)."""
        return self._db.where

    # ------------------------------------------------------------------ transactions

    @contextmanager
    def _tx(self, write: bool) -> Iterator[Any]:
        """One transaction: a write takes the database's write lock first, then reads (SQLite
        ``BEGIN IMMEDIATE``; PostgreSQL an advisory lock), a read is one snapshot."""
        if os.getpid() != self._pid:  # forked child: the parent's lock state means nothing here
            self._pid, self._write_lock = os.getpid(), threading.Lock()
        conn = self._db.acquire()
        lock = self._write_lock if write else None
        try:
            if lock is not None:
                if not lock.acquire(timeout=self.busy_timeout_s):
                    raise Busy("workspace database is busy (in-process writers)", hint="retry shortly")
            try:
                self._db.begin(conn, write)
                try:
                    yield conn
                    self._db.commit(conn)
                except BaseException:
                    self._db.rollback(conn)
                    raise
            finally:
                if lock is not None:
                    lock.release()
        except TapasError:
            raise
        except Exception as exc:
            err = self._db.error(exc)
            if err is None:
                raise
            raise err from None
        finally:
            self._db.release(conn)

    def _migrate(self) -> None:
        with self._tx(write=True) as conn:
            conn.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")
            row = conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
            current = row[0] or 0
            if current > SCHEMA_VERSION:
                raise ConfigError(
                    f"workspace database {self._db.where} has schema version {current}, "
                    f"newer than this TAPAS-MCP supports ({SCHEMA_VERSION})",
                    hint="upgrade tapas-mcp or point TAPAS_HOME (or db_url) elsewhere",
                    details={"schema_version": current, "supported": SCHEMA_VERSION},
                )
            for version, statements in MIGRATIONS:
                if version <= current:
                    continue
                for stmt in statements:
                    conn.execute(self._db.ddl(stmt))
                conn.execute("DELETE FROM schema_version")
                conn.execute("INSERT INTO schema_version(version) VALUES (?)", (version,))
                log.info("workspace database %s migrated to schema %d", self._db.where, version)

    def close(self) -> None:
        """Close every pooled connection; later calls raise. Idempotent."""
        self._db.close()

    def __enter__(self) -> "WorkspaceStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def schema_version(self) -> int:
        """The schema version of the open database."""
        with self._tx(write=False) as conn:
            return int(conn.execute("SELECT MAX(version) FROM schema_version").fetchone()[0])

    # ------------------------------------------------------------------ internals

    def _require(self, conn: Any, ws: str) -> tuple:
        """The workspace's row if it exists and is this owner's; else NotFound (another owner's id
        answers exactly as an unknown one)."""
        row = conn.execute(
            "SELECT id, title, created_at, updated_at, source, state_version FROM workspaces WHERE id = ? AND owner = ?",
            (ws, self.owner),
        ).fetchone()
        if row is None:
            deleted = self._was_deleted(conn, ws)
            raise NotFound(
                f"workspace {ws} " + ("was deleted" if deleted else "does not exist"),
                hint="create a workspace first (or list the existing ones)",
                details={"workspace_id": ws, **({"deleted": True} if deleted else {})},
            )
        return row

    def _was_deleted(self, conn: Any, ws: str) -> bool:
        return conn.execute("SELECT 1 FROM deleted_workspaces WHERE id_sha256 = ? AND owner = ?",
                            (sha256_text(ws), self.owner)).fetchone() is not None

    def _info(self, conn: Any, row: tuple) -> WorkspaceInfo:
        return WorkspaceInfo(
            id=row[0],
            title=row[1],
            created_at=row[2],
            updated_at=row[3],
            source=row[4],
            state_version=row[5],
            versions=self._versions(conn, row[0]),
        )

    @staticmethod
    def _touch(conn: Any, ws: str, now: str) -> None:
        conn.execute("UPDATE workspaces SET updated_at = ? WHERE id = ?", (now, ws))

    @staticmethod
    def _limit(limit: object, offset: object = 0) -> tuple[int, int]:
        return _check_int("limit", limit, minimum=1, maximum=MAX_LIMIT), _check_int("offset", offset, minimum=0)

    # ------------------------------------------------------------------ workspaces

    def create(self, title: str | None = None, *, source: str | None = None,
               _commit: Sequence[tuple[str, str, str, str]] = (),
               _domain: tuple[str, int] | None = None) -> WorkspaceInfo:
        """Create an empty workspace with a fresh random id (see :meth:`create_with` for one with
        its first versions)."""
        if title is not None:
            title = _check_text("title", title, max_bytes=4 * MAX_TITLE_CHARS)
            if len(title) > MAX_TITLE_CHARS:
                raise InvalidInput(f"title is longer than {MAX_TITLE_CHARS} characters", details={"field": "title"})
        if source is not None and source not in ("code", "pddl"):
            raise InvalidInput(f"source must be 'code' or 'pddl', not {source!r}", details={"field": "source"})
        now = _now()
        with self._tx(write=True) as conn:
            for _ in range(5):
                ws = new_workspace_id()
                if conn.execute(
                    "INSERT INTO workspaces(id, title, created_at, updated_at, source, owner) VALUES (?, ?, ?, ?, ?, ?) "
                    "ON CONFLICT DO NOTHING",
                    (ws, title, now, now, source, self.owner),
                ).rowcount == 1:
                    break  # else an 80-bit collision: draw again
            else:  # pragma: no cover
                raise TapasError("could not allocate a workspace id", code="storage_error")
            for kind, text, author, reason in _commit:  # checked by create_with
                conn.execute(
                    "INSERT INTO artifacts(workspace_id, kind, version, text, sha256, size, author, reason, created_at,"
                    " diff) VALUES (?, ?, 1, ?, ?, ?, ?, ?, ?, NULL)",
                    (ws, kind, text, sha256_text(text), len(text.encode("utf-8")), author, reason, now))
            if _domain is not None:  # checked by create_with
                self.link_domain(conn, ws, *_domain)
            return self._info(conn, self._require(conn, ws))

    def get(self, ws: str) -> WorkspaceInfo:
        """Metadata of one workspace (NotFound if unknown)."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            return self._info(conn, self._require(conn, ws))

    def exists(self, ws: str) -> bool:
        """True if a (well-formed) workspace id exists."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            return conn.execute("SELECT 1 FROM workspaces WHERE id = ? AND owner = ?",
                                (ws, self.owner)).fetchone() is not None

    def list(self, limit: int = 50, offset: int = 0) -> list[WorkspaceInfo]:
        """Workspaces, most recently updated first."""
        limit, offset = self._limit(limit, offset)
        with self._tx(write=False) as conn:
            rows = conn.execute(
                "SELECT id, title, created_at, updated_at, source, state_version FROM workspaces WHERE owner = ? "
                f"ORDER BY updated_at DESC, {self._db.rowid} DESC LIMIT ? OFFSET ?",
                (self.owner, limit, offset),
            ).fetchall()
            return [self._info(conn, r) for r in rows]

    def owners(self) -> list[str]:
        """Every owner that has a workspace (for administration, e.g. ``tapas-mcp gc``, which runs
        once per owner through :meth:`for_owner`), sorted."""
        with self._tx(write=False) as conn:
            return [r[0] for r in conn.execute("SELECT DISTINCT owner FROM workspaces ORDER BY owner").fetchall()]

    def count(self) -> int:
        """Number of workspaces."""
        with self._tx(write=False) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM workspaces WHERE owner = ?", (self.owner,)).fetchone()[0])

    def ensure(self, ws: str | None, title: str | None = None) -> tuple[WorkspaceInfo, bool]:
        """``(info, created)``: the existing workspace ``ws``, or a new one when ``ws`` is None.

        ``title`` names the new workspace, or renames ``ws`` when it differs. An unknown id raises
        NotFound (ids are never chosen by the caller, so they stay unguessable).
        """
        if ws is None:
            return self.create(title), True
        info = self.get(ws)
        if title is not None and title != info.title:
            info = self.update(ws, title=title)
        return info, False

    def update(self, ws: str, *, title: str | None = None, source: str | None = None) -> WorkspaceInfo:
        """Change the title and/or source of a workspace (None leaves a field as it is)."""
        validate_workspace_id(ws)
        if title is not None:
            _check_text("title", title, max_bytes=4 * MAX_TITLE_CHARS)
            if len(title) > MAX_TITLE_CHARS:
                raise InvalidInput(f"title is longer than {MAX_TITLE_CHARS} characters", details={"field": "title"})
        if source is not None and source not in ("code", "pddl"):
            raise InvalidInput(f"source must be 'code' or 'pddl', not {source!r}", details={"field": "source"})
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            now = _now()
            if title is not None:
                conn.execute("UPDATE workspaces SET title = ? WHERE id = ?", (title, ws))
            if source is not None:
                conn.execute("UPDATE workspaces SET source = ? WHERE id = ?", (source, ws))
            self._touch(conn, ws, now)
            return self._info(conn, self._require(conn, ws))

    #: the tables keyed by workspace (``delete`` empties each of the id; ``workspaces`` last)
    OWNED_TABLES = ("artifacts", "builds", "plans", "leases", "calls", "workspace_domains")

    def delete(self, ws: str, *, updated_before: str | None = None, only_if_empty: bool = False) -> dict[str, int]:
        """Delete a workspace with everything keyed by it, in one transaction; returns the rows
        removed per table (``{"artifacts": n, "builds": n, "plans": n, "calls": n, ...}``).

        The call log loses the workspace's calls and also the lines that name it only in their
        arguments (``args._workspace``: a call on it that was logged while the id was unknown).
        Refused with :class:`Busy` while a live lease is held on it (a running execute_plan; see
        :meth:`lease`). ``updated_before`` (an ISO timestamp) and ``only_if_empty`` (no committed
        artifact) are conditions checked in the same transaction: when one no longer holds (the
        workspace was used meanwhile) :class:`Conflict` is raised and nothing is deleted.
        """
        validate_workspace_id(ws)
        with self._tx(write=True) as conn:
            row = self._require(conn, ws)
            live = self._live_leases(conn, ws)
            if live:
                raise Busy(
                    f"workspace {ws} is in use by {', '.join(sorted({h for h, _ in live}))}; it is not deleted",
                    hint="retry once that call has finished",
                    details={"workspace": ws, "in_use_by": sorted({h for h, _ in live})},
                )
            if updated_before is not None and row[3] >= updated_before:
                raise Conflict(f"workspace {ws} was updated at {row[3]}, after {updated_before}; it is not deleted",
                               details={"workspace_id": ws, "updated_at": row[3]})
            if only_if_empty and conn.execute("SELECT 1 FROM artifacts WHERE workspace_id = ? LIMIT 1",
                                              (ws,)).fetchone() is not None:
                raise Conflict(f"workspace {ws} has committed versions; it is not deleted",
                               details={"workspace_id": ws})
            removed = {}
            for table in self.OWNED_TABLES:
                cur = conn.execute(f"DELETE FROM {table} WHERE workspace_id = ?", (ws,))
                removed[table] = cur.rowcount
            cur = conn.execute(
                f"DELETE FROM calls WHERE workspace_id IS NULL AND {self._db.args_names_workspace}", (ws,))
            removed["calls"] += cur.rowcount
            # the shared-domain versions it contributed stay, without its id
            conn.execute("UPDATE shared_domains SET origin_workspace = NULL WHERE origin_workspace = ?", (ws,))
            conn.execute("DELETE FROM workspaces WHERE id = ?", (ws,))
            conn.execute("INSERT INTO deleted_workspaces(id_sha256, deleted_at, owner) VALUES (?, ?, ?) ON CONFLICT "
                         "(id_sha256) DO UPDATE SET deleted_at = excluded.deleted_at, owner = excluded.owner",
                         (sha256_text(ws), _now(), self.owner))
            return removed

    def idle(self, updated_before: str, *, include_accepted: bool = False, limit: int = MAX_LIMIT) -> list[WorkspaceInfo]:
        """Workspaces last updated before ``updated_before`` (an ISO timestamp), oldest first; only
        those without a committed artifact unless ``include_accepted`` (the candidates of a gc)."""
        _check_text("updated_before", updated_before, max_bytes=64, allow_empty=False)
        limit, _ = self._limit(limit)
        empty = "" if include_accepted else "AND NOT EXISTS (SELECT 1 FROM artifacts a WHERE a.workspace_id = w.id) "
        with self._tx(write=False) as conn:
            rows = conn.execute(
                "SELECT id, title, created_at, updated_at, source, state_version FROM workspaces w "
                f"WHERE owner = ? AND updated_at < ? {empty}ORDER BY updated_at, {self._db.rowid} LIMIT ?",
                (self.owner, updated_before, limit),
            ).fetchall()
            return [self._info(conn, r) for r in rows]
