"""The two databases of the workspace store behind one small interface.

:class:`~tapas_mcp.workspaces.store.WorkspaceStore` writes its SQL once (SQLite's ``?``
placeholders, the schema in :data:`~tapas_mcp.workspaces.store.MIGRATIONS`); a :class:`Backend`
supplies what differs:

* connections (a pool) and the transaction boundaries: SQLite ``BEGIN IMMEDIATE`` for a write (the
  file's write lock first, then the reads), PostgreSQL ``BEGIN`` + a transaction-scoped advisory
  lock per schema (:mod:`tapas_mcp.workspaces.postgres`): the same one-writer-at-a-time rule, so a
  version is allocated after every earlier commit is visible and two commits on one base end as one
  version and one :class:`~tapas_mcp.errors.Conflict`; reads are one snapshot on both;
* the dialect: placeholders, identity columns, the insertion-order column (``rowid``), the JSON
  look-up of the call log;
* which driver errors mean "busy, retry" (:class:`~tapas_mcp.errors.Busy`) and which are storage
  errors.

:func:`tapas_mcp.workspaces.store.open_backend` picks one from the store's target: a
``postgresql://`` URL or a SQLite path.
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
from pathlib import Path
from typing import Any

from tapas_mcp.errors import Busy, TapasError

__all__ = ["Backend", "SqliteBackend", "is_postgres_url"]

log = logging.getLogger(__name__)


def is_postgres_url(target: object) -> bool:
    """True for a ``postgresql://`` (or ``postgres://``) connection URL."""
    return isinstance(target, str) and target.split("://", 1)[0].lower() in ("postgresql", "postgres") \
        and "://" in target


class Backend:
    """What the store needs from a database (see the module docstring)."""

    #: ``sqlite`` or ``postgresql``
    kind = ""
    #: the column that orders workspaces by insertion (SQLite's implicit ``rowid``)
    rowid = "rowid"
    #: a WHERE fragment: the call log line names the workspace ``?`` in ``args._workspace``
    args_names_workspace = "json_valid(args) AND json_extract(args, '$._workspace') = ?"
    #: where the data lives, for messages (a path, or a URL without its password)
    where = ""

    def acquire(self) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def release(self, conn: Any) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def begin(self, conn: Any, write: bool) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def commit(self, conn: Any) -> None:
        conn.execute("COMMIT")

    def rollback(self, conn: Any) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def ddl(self, statement: str) -> str:
        """A migration statement in this dialect (the migrations are written for SQLite)."""
        return statement

    def insert(self, conn: Any, sql: str, params: tuple) -> int:
        """Run an INSERT into a table with an ``id`` identity column; return the new id."""
        return int(conn.execute(sql, params).lastrowid)

    def ids_follow(self, conn: Any, table: str) -> None:
        """After rows were inserted with explicit ids: the next generated id follows the largest."""

    def error(self, exc: BaseException) -> TapasError | None:
        """The structured error for a driver exception (None: not this driver's)."""
        return None


def _sqlite_busy(exc: sqlite3.OperationalError) -> bool:
    msg = str(exc).lower()
    return "locked" in msg or "busy" in msg


class SqliteBackend(Backend):
    """The embedded default: one SQLite file (WAL, ``synchronous=FULL``, foreign keys on,
    ``busy_timeout`` so writers of other processes wait instead of failing), pooled connections."""

    kind = "sqlite"

    def __init__(self, path: str | os.PathLike[str], *, busy_timeout_s: float, max_idle: int) -> None:
        self.path = Path(path)
        self.where = str(self.path)
        self.busy_timeout_s = busy_timeout_s
        self._max_idle = max_idle
        self._pool: list[sqlite3.Connection] = []
        self._all: set[sqlite3.Connection] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._pid = os.getpid()
        self._prepare_files()

    def _prepare_files(self) -> None:
        parent = self.path.parent
        missing: list[Path] = []
        p = parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        for d in missing:  # mkdir's mode is filtered by the umask: enforce it on what we created
            try:
                os.chmod(d, 0o700)
            except OSError:  # pragma: no cover
                pass
        if not self.path.exists():
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            os.close(fd)

    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(str(self.path), timeout=self.busy_timeout_s, isolation_level=None,
                               check_same_thread=False)
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(self.busy_timeout_s * 1000)}")
            mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":  # pragma: no cover - e.g. an unsupported filesystem
                log.warning("SQLite journal_mode is %s, not wal, for %s", mode, self.path)
            conn.execute("PRAGMA synchronous = FULL")
            conn.execute("PRAGMA foreign_keys = ON")
        except sqlite3.OperationalError as exc:
            conn.close()
            if _sqlite_busy(exc):
                raise Busy("workspace database is busy", hint="retry shortly") from None
            raise TapasError(f"cannot open workspace database {self.path}: {exc}", code="storage_error") from None
        except BaseException:
            conn.close()
            raise
        return conn

    def acquire(self) -> sqlite3.Connection:
        with self._lock:
            if self._closed:
                raise TapasError("workspace store is closed", code="storage_error")
            if os.getpid() != self._pid:
                # forked child: never reuse the parent's connections (do not close them either)
                self._pool, self._all, self._pid = [], set(), os.getpid()
            if self._pool:
                return self._pool.pop()
        conn = self._connect()
        with self._lock:
            self._all.add(conn)
        return conn

    def release(self, conn: sqlite3.Connection) -> None:
        if conn.in_transaction:  # pragma: no cover - defensive
            try:
                conn.rollback()
            except sqlite3.Error:
                pass
        with self._lock:
            if not self._closed and len(self._pool) < self._max_idle and conn in self._all:
                self._pool.append(conn)
                return
            self._all.discard(conn)
        conn.close()

    def close(self) -> None:
        with self._lock:
            self._closed = True
            idle, self._pool = self._pool, []
            for conn in idle:
                self._all.discard(conn)
        for conn in idle:
            try:
                conn.close()
            except sqlite3.Error:  # pragma: no cover
                pass

    def begin(self, conn: sqlite3.Connection, write: bool) -> None:
        conn.execute("BEGIN IMMEDIATE" if write else "BEGIN")

    def rollback(self, conn: sqlite3.Connection) -> None:
        if conn.in_transaction:
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:  # pragma: no cover
                pass

    def error(self, exc: BaseException) -> TapasError | None:
        if isinstance(exc, sqlite3.OperationalError) and _sqlite_busy(exc):
            return Busy("workspace database is busy", hint="retry shortly", details={"sqlite": str(exc)})
        if isinstance(exc, sqlite3.DatabaseError):
            return TapasError(f"workspace database error: {exc}", code="storage_error")
        return None
