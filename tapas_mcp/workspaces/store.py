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

import base64
import copy
import json
import logging
import math
import os
import re
import secrets
import socket
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from tapas_mcp.config import DEFAULT_OWNER, OWNER_RE
from tapas_mcp.errors import Busy, ConfigError, Conflict, InvalidInput, NotFound, TapasError
from tapas_mcp.workspaces.backend import Backend, SqliteBackend, is_postgres_url
from tapas_mcp.workspaces.checks import (
    MAX_REASON_CHARS,
    WORKSPACE_ID_RE,
    _check_int,
    _check_text,
    _now,
    sha256_text,
    unified_diff,
    validate_workspace_id,
)
from tapas_mcp.workspaces.domains import DOMAIN_MIGRATION, SharedDomains, validate_domain_name
from tapas_mcp.workspaces.models import (
    ARTIFACT_KINDS,
    CODE_KINDS,
    ArtifactVersion,
    BuildRecord,
    CallRecord,
    PlanRecord,
    WorkspaceInfo,
    WorkspaceState,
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
]

log = logging.getLogger(__name__)

_AUTHOR_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:@/-]{0,63}")
_TOOL_RE = re.compile(r"[A-Za-z0-9_.:/-]{1,128}")
_OUTCOME_RE = re.compile(r"[A-Za-z0-9_.:-]{1,64}")

DEFAULT_MAX_TEXT_BYTES = 2_000_000
DEFAULT_MAX_JSON_BYTES = 8_000_000
#: the agents' state lives here: short-term memory, suspended conversations (messages with code, one
#: per generation waiting for the user), cached translations; a real model's conversations are large
DEFAULT_MAX_STATE_BYTES = 4_000_000
DEFAULT_MAX_ARGS_BYTES = 4_096
MAX_TITLE_CHARS = 200
MAX_LIMIT = 1_000
#: a lease older than this is stale whatever its process (executions are bounded far below it)
LEASE_MAX_AGE_S = 12 * 3600
#: a world lease not renewed for this long is stale whatever its process (its holder renews it
#: every :data:`WORLD_LEASE_RENEW_S` while it runs, so only a dead holder on another host ages)
WORLD_LEASE_MAX_AGE_S = 120.0
WORLD_LEASE_RENEW_S = 20.0

# --------------------------------------------------------------------------------------------
# schema

#: Ordered migrations: ``(version, [statements])``.  Append new entries; never edit old ones.
MIGRATIONS: list[tuple[int, list[str]]] = [
    (
        1,
        [
            """CREATE TABLE workspaces (
                id            TEXT PRIMARY KEY,
                title         TEXT,
                created_at    TEXT NOT NULL,
                updated_at    TEXT NOT NULL,
                source        TEXT CHECK (source IS NULL OR source IN ('code', 'pddl')),
                state         TEXT NOT NULL DEFAULT '{}',
                state_version INTEGER NOT NULL DEFAULT 0,
                state_updated_at TEXT
            )""",
            "CREATE INDEX workspaces_updated ON workspaces(updated_at)",
            """CREATE TABLE artifacts (
                id           INTEGER PRIMARY KEY AUTOINCREMENT,
                workspace_id TEXT NOT NULL REFERENCES workspaces(id) ON DELETE CASCADE,
                kind         TEXT NOT NULL CHECK (kind IN
                               ('domain', 'initial_state', 'goal', 'domain_pddl', 'problem_pddl')),
                version      INTEGER NOT NULL CHECK (version >= 1),
                text         TEXT NOT NULL,
                sha256       TEXT NOT NULL,
                size         INTEGER NOT NULL,
                author       TEXT NOT NULL,
                reason       TEXT NOT NULL DEFAULT '',
                created_at   TEXT NOT NULL,
                diff         TEXT,
                UNIQUE (workspace_id, kind, version)
            )""",
            """CREATE TABLE builds (
                id           INTEGER PRIMARY KEY AUTOINCREMENT,
                workspace_id TEXT NOT NULL REFERENCES workspaces(id) ON DELETE CASCADE,
                created_at   TEXT NOT NULL,
                ok           INTEGER,
                data         TEXT NOT NULL,
                sources      TEXT NOT NULL
            )""",
            "CREATE INDEX builds_ws ON builds(workspace_id, id)",
            """CREATE TABLE plans (
                id           INTEGER PRIMARY KEY AUTOINCREMENT,
                workspace_id TEXT NOT NULL REFERENCES workspaces(id) ON DELETE CASCADE,
                created_at   TEXT NOT NULL,
                origin       TEXT NOT NULL CHECK (origin IN ('code', 'pddl')),
                status       TEXT,
                data         TEXT NOT NULL,
                sources      TEXT NOT NULL
            )""",
            "CREATE INDEX plans_ws ON plans(workspace_id, id)",
            # no foreign key: calls that failed on an unknown workspace are logged too
            """CREATE TABLE calls (
                id           INTEGER PRIMARY KEY AUTOINCREMENT,
                workspace_id TEXT,
                created_at   TEXT NOT NULL,
                tool         TEXT NOT NULL,
                args         TEXT NOT NULL,
                outcome      TEXT NOT NULL,
                elapsed_s    REAL NOT NULL
            )""",
            "CREATE INDEX calls_ws ON calls(workspace_id, id)",
        ],
    ),
    (
        2,
        [
            # a long operation (execute_plan) holds a lease on its workspace: delete refuses while a
            # live one exists; a lease whose process died (same host, pid gone) is stale and ignored
            """CREATE TABLE leases (
                id           INTEGER PRIMARY KEY AUTOINCREMENT,
                workspace_id TEXT NOT NULL REFERENCES workspaces(id) ON DELETE CASCADE,
                holder       TEXT NOT NULL,
                host         TEXT NOT NULL,
                pid          INTEGER NOT NULL,
                created_at   TEXT NOT NULL
            )""",
            "CREATE INDEX leases_ws ON leases(workspace_id)",
            # the SHA-256 of each deleted id (never the id): a call still running on a workspace when
            # it was deleted is logged without the id, and a later call hears "was deleted"
            """CREATE TABLE deleted_workspaces (
                id_sha256    TEXT PRIMARY KEY,
                deleted_at   TEXT NOT NULL
            )""",
        ],
    ),
    # shared domains: named, numbered versions, and the link of each workspace started from one
    (3, DOMAIN_MIGRATION),
    (
        4,
        [
            # per-client owners (HTTP tokens mapped to owner names): every workspace, call-log line
            # and deleted id belongs to one; rows written before owners existed are the default owner's
            f"ALTER TABLE workspaces ADD COLUMN owner TEXT NOT NULL DEFAULT '{DEFAULT_OWNER}'",
            "CREATE INDEX workspaces_owner ON workspaces(owner, updated_at)",
            f"ALTER TABLE calls ADD COLUMN owner TEXT NOT NULL DEFAULT '{DEFAULT_OWNER}'",
            f"ALTER TABLE deleted_workspaces ADD COLUMN owner TEXT NOT NULL DEFAULT '{DEFAULT_OWNER}'",
            # shared domains stay shared by every owner; each version records its author's owner
            f"ALTER TABLE shared_domains ADD COLUMN owner TEXT NOT NULL DEFAULT '{DEFAULT_OWNER}'",
            # execute_plan's one-execution-per-world lock, held by one replica (or runtime) at a time
            """CREATE TABLE world_leases (
                world        TEXT PRIMARY KEY,
                token        TEXT NOT NULL,
                holder       TEXT NOT NULL,
                host         TEXT NOT NULL,
                pid          INTEGER NOT NULL,
                created_at   TEXT NOT NULL,
                renewed_at   TEXT NOT NULL
            )""",
        ],
    ),
]
SCHEMA_VERSION = MIGRATIONS[-1][0]


# --------------------------------------------------------------------------------------------
# helpers


def new_workspace_id() -> str:
    """A fresh random id: ``"ws-"`` + 16 lowercase base32 characters (80 bits from :mod:`secrets`)."""
    return "ws-" + base64.b32encode(secrets.token_bytes(10)).decode("ascii").lower()


def validate_owner(owner: object) -> str:
    """Return ``owner`` if it is an owner name (letters, digits, ``_ . @ -``; at most 64), else
    raise :class:`InvalidInput`."""
    if not isinstance(owner, str) or not OWNER_RE.fullmatch(owner):
        raise InvalidInput(f"invalid owner name {owner!r}",
                           hint="letters, digits and _ . @ - (at most 64 characters, starting with a letter or digit)",
                           details={"field": "owner"})
    return owner


def validate_kind(kind: object) -> str:
    """Return ``kind`` if it is an artifact kind, else raise :class:`InvalidInput`."""
    if not isinstance(kind, str) or kind not in ARTIFACT_KINDS:
        raise InvalidInput(
            f"unknown artifact kind {kind!r}",
            hint=f"use one of: {', '.join(ARTIFACT_KINDS)}",
            details={"field": "kind"},
        )
    return kind


def _to_json_dict(name: str, value: object, *, max_bytes: int) -> tuple[dict[str, Any], str]:
    """Validate a JSON object (dict or pydantic model) and return it with its canonical dump."""
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="json")
    if not isinstance(value, Mapping):
        raise InvalidInput(f"{name} must be a JSON object (dict), got {type(value).__name__}", details={"field": name})
    try:
        text = json.dumps(dict(value), ensure_ascii=False, separators=(",", ":"), allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} is not JSON-serialisable: {exc}", details={"field": name}) from None
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError:
        raise InvalidInput(f"{name} contains invalid Unicode (lone surrogate)", details={"field": name}) from None
    if size > max_bytes:
        raise InvalidInput(
            f"{name} is too large: {size} bytes of JSON (limit {max_bytes})", details={"field": name, "size": size}
        )
    return json.loads(text), text


def _summarize(value: Any, depth: int = 0) -> Any:
    """Shrink an arguments structure for the call log (long strings, long lists, deep nesting)."""
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="json")
    if value is None or isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, str):
        value = value.encode("utf-8", "replace").decode("utf-8")  # lone surrogates -> '?'
        return value if len(value) <= 300 else value[:300] + f"...(+{len(value) - 300} chars)"
    if depth >= 4:
        return _summarize(repr(value), depth)
    if isinstance(value, Mapping):
        items = list(value.items())
        out = {_summarize(str(k)[:100], depth): _summarize(v, depth + 1) for k, v in items[:50]}
        if len(items) > 50:
            out["..."] = f"+{len(items) - 50} keys"
        return out
    if isinstance(value, (list, tuple, set, frozenset)):
        seq = list(value)
        out_list = [_summarize(v, depth + 1) for v in seq[:20]]
        if len(seq) > 20:
            out_list.append(f"...(+{len(seq) - 20} items)")
        return out_list
    return _summarize(repr(value), depth)


def _pid_alive(pid: int) -> bool:
    """True when a process ``pid`` exists on this host (signal 0 checks, sends nothing)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True



def open_backend(target: str | os.PathLike[str], *, busy_timeout_s: float, max_idle: int) -> Backend:
    """A ``postgresql://`` URL opens :class:`~tapas_mcp.workspaces.postgres.PostgresBackend` (the
    optional extra ``postgres``); anything else is the path of a SQLite file."""
    if is_postgres_url(target):
        from tapas_mcp.workspaces.postgres import PostgresBackend

        return PostgresBackend(str(target), busy_timeout_s=busy_timeout_s, max_size=max_idle)
    if isinstance(target, str) and "://" in target:
        raise ConfigError(f"unsupported workspace database URL scheme {target.split('://', 1)[0]!r}",
                          hint="use postgresql://USER:PASSWORD@HOST:PORT/DB, or unset db_url for the "
                               "embedded SQLite file")
    return SqliteBackend(target, busy_timeout_s=busy_timeout_s, max_idle=max_idle)


# --------------------------------------------------------------------------------------------
# the store


class WorkspaceStore(SharedDomains):
    """Thread- and process-safe store of workspaces (and of the shared domains, see
    :mod:`tapas_mcp.workspaces.domains`) on SQLite or PostgreSQL (:mod:`tapas_mcp.workspaces.backend`).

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

    @staticmethod
    def _versions(conn: Any, ws: str) -> dict[str, int]:
        rows = conn.execute(
            "SELECT kind, MAX(version) FROM artifacts WHERE workspace_id = ? GROUP BY kind", (ws,)
        ).fetchall()
        found = {k: v for k, v in rows}
        return {k: found[k] for k in ARTIFACT_KINDS if k in found}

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
    def _head(conn: Any, ws: str, kind: str) -> tuple[int, str, str] | None:
        row = conn.execute(
            "SELECT version, text, sha256 FROM artifacts WHERE workspace_id = ? AND kind = ? "
            "ORDER BY version DESC LIMIT 1",
            (ws, kind),
        ).fetchone()
        return None if row is None else (row[0], row[1], row[2])

    _ART_COLS = "workspace_id, kind, version, sha256, size, author, reason, created_at, diff"

    @staticmethod
    def _art(row: tuple, text: str | None, unchanged: bool = False) -> ArtifactVersion:
        return ArtifactVersion(
            workspace_id=row[0],
            kind=row[1],
            version=row[2],
            sha256=row[3],
            size=row[4],
            author=row[5],
            reason=row[6],
            created_at=row[7],
            diff=row[8],
            text=text,
            unchanged=unchanged,
        )

    def _check_sources(self, conn: Any, ws: str, sources: object) -> dict[str, int]:
        if sources is None:
            return {}
        if not isinstance(sources, Mapping):
            raise InvalidInput("sources must be a dict {artifact kind: version}", details={"field": "sources"})
        out: dict[str, int] = {}
        for kind, version in sources.items():
            validate_kind(kind)
            _check_int(f"sources[{kind!r}]", version, minimum=1)
            exists = conn.execute(
                "SELECT 1 FROM artifacts WHERE workspace_id = ? AND kind = ? AND version = ?", (ws, kind, version)
            ).fetchone()
            if exists is None:
                raise InvalidInput(
                    f"sources refers to {kind} version {version}, which workspace {ws} does not have",
                    details={"field": "sources", "kind": kind, "version": version},
                )
            out[kind] = version
        return {k: out[k] for k in ARTIFACT_KINDS if k in out}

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

    # ------------------------------------------------------------------ leases

    @contextmanager
    def lease(self, ws: str, holder: str) -> Iterator[int]:
        """Hold a lease on ``ws`` while the block runs (NotFound if the workspace does not exist):
        :meth:`delete` refuses meanwhile, in this process and in any other sharing the database.
        A lease left by a process that died is stale (same host, its pid gone) and ignored."""
        validate_workspace_id(ws)
        if not isinstance(holder, str) or not _TOOL_RE.fullmatch(holder):
            raise InvalidInput(f"invalid lease holder {holder!r}", details={"field": "holder"})
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            lease_id = self._db.insert(
                conn, "INSERT INTO leases(workspace_id, holder, host, pid, created_at) VALUES (?, ?, ?, ?, ?)",
                (ws, holder, socket.gethostname(), os.getpid(), _now()))
        try:
            yield lease_id
        finally:
            try:
                with self._tx(write=True) as conn:
                    conn.execute("DELETE FROM leases WHERE id = ?", (lease_id,))
            except TapasError:  # the store closed or is busy: the lease goes stale with this process
                log.warning("lease %d on %s not released", lease_id, ws, exc_info=True)

    @contextmanager
    def world_lease(self, world: str, holder: str = "execute_plan") -> Iterator[str]:
        """Hold the lease of ``world`` (one per world id in the whole database) while the block
        runs; :class:`Busy` when a live holder has it (another replica or runtime over this
        database). A lease is stale, and taken over, when its process died (same host, pid gone) or
        it was not renewed for :data:`WORLD_LEASE_MAX_AGE_S`; while held it is renewed every
        :data:`WORLD_LEASE_RENEW_S` (a background thread), and it is released on every exit."""
        if not isinstance(world, str) or not _TOOL_RE.fullmatch(world):
            raise InvalidInput(f"invalid world name {world!r}", details={"field": "world"})
        if not isinstance(holder, str) or not _TOOL_RE.fullmatch(holder):
            raise InvalidInput(f"invalid lease holder {holder!r}", details={"field": "holder"})
        token = f"{self.replica}:{secrets.token_hex(4)}"
        here, pid = socket.gethostname(), os.getpid()
        with self._tx(write=True) as conn:
            row = conn.execute("SELECT token, host, pid, renewed_at FROM world_leases WHERE world = ?",
                               (world,)).fetchone()
            if row is not None:
                oldest = (datetime.now(timezone.utc) - timedelta(seconds=WORLD_LEASE_MAX_AGE_S)).isoformat(
                    timespec="microseconds")
                if not ((row[1] == here and not _pid_alive(row[2])) or row[3] < oldest):
                    raise Busy(f"another execute_plan is running in the {world} world",
                               hint="retry when it has finished", details={"world": world})
                log.warning("world lease on %s taken over from a stale holder", world)
                conn.execute("DELETE FROM world_leases WHERE world = ?", (world,))
            now = _now()
            conn.execute("INSERT INTO world_leases(world, token, holder, host, pid, created_at, renewed_at) "
                         "VALUES (?, ?, ?, ?, ?, ?, ?)", (world, token, holder, here, pid, now, now))
        stop = threading.Event()

        def renew() -> None:
            while not stop.wait(WORLD_LEASE_RENEW_S):
                try:
                    with self._tx(write=True) as conn:
                        conn.execute("UPDATE world_leases SET renewed_at = ? WHERE world = ? AND token = ?",
                                     (_now(), world, token))
                except Exception:  # the next tick retries; a holder that cannot renew goes stale
                    log.warning("world lease on %s not renewed", world, exc_info=True)

        renewer = threading.Thread(target=renew, name=f"tapas-world-lease-{world}", daemon=True)
        renewer.start()
        try:
            yield token
        finally:
            stop.set()
            renewer.join(timeout=5)
            try:
                with self._tx(write=True) as conn:
                    conn.execute("DELETE FROM world_leases WHERE world = ? AND token = ?", (world, token))
            except TapasError:  # the store closed or is busy: the lease goes stale with this process
                log.warning("world lease on %s not released", world, exc_info=True)

    @staticmethod
    def _live_leases(conn: Any, ws: str) -> list[tuple[str, int]]:
        """``(holder, lease id)`` of the leases on ``ws`` whose process may still run (and that are
        younger than :data:`LEASE_MAX_AGE_S`, so a reused pid cannot block a workspace forever)."""
        here = socket.gethostname()
        oldest = (datetime.now(timezone.utc) - timedelta(seconds=LEASE_MAX_AGE_S)).isoformat(timespec="microseconds")
        live = []
        for lease_id, holder, host, pid, created in conn.execute(
                "SELECT id, holder, host, pid, created_at FROM leases WHERE workspace_id = ?", (ws,)).fetchall():
            if (host == here and not _pid_alive(pid)) or created < oldest:
                continue
            live.append((holder, lease_id))
        return live

    # ------------------------------------------------------------------ artifacts

    def commit(
        self,
        ws: str,
        kind: str,
        text: str,
        author: str = "client",
        reason: str = "",
        base_version: int | None = None,
        requires: Mapping[str, int] | None = None,
    ) -> ArtifactVersion:
        """Commit a new version of artifact ``kind``; returns it (text included).

        ``base_version`` (optional) is the version the change was based on (0 = "no version yet");
        if it is not the current version, :class:`Conflict` is raised and nothing is written.
        ``requires`` (optional) ``{other kind: version}``: the versions of other artifacts the text
        was built against; checked in the same transaction (a newer one is a :class:`Conflict`).
        Committing text identical to the current version writes nothing and returns the current
        version with ``unchanged=True``.  The first commit of a workspace without a ``source``
        sets it ('code' for UP code kinds, 'pddl' for PDDL kinds).
        """
        validate_workspace_id(ws)
        self._check_commit(kind, text, author, reason)
        if base_version is not None:
            _check_int("base_version", base_version, minimum=0)
        digest = sha256_text(text)
        size = len(text.encode("utf-8"))

        # Compute the (possibly expensive) diff outside the write lock against the head we see
        # now; inside the transaction it is recomputed only if the head moved meanwhile.
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            seen = self._head(conn, ws, kind)
        pre_diff = self._diff_for(kind, seen, text, digest)

        with self._tx(write=True) as conn:
            self._require(conn, ws)
            head = self._head(conn, ws, kind)
            current = head[0] if head else 0
            if base_version is not None and base_version != current:
                raise Conflict(
                    f"{kind} of workspace {ws} is at version {current}, not {base_version}",
                    hint=f"re-read {kind} version {current} and base the change on it",
                    details={"workspace_id": ws, "kind": kind, "current_version": current, "base_version": base_version},
                )
            if requires:
                now_versions = self._versions(conn, ws)
                moved = {k: now_versions.get(k, 0) for k, v in requires.items() if now_versions.get(k, 0) != v}
                if moved:
                    raise Conflict(
                        f"{kind} of workspace {ws} was built against {dict(requires)}, but "
                        + ", ".join(f"{k} is now at version {v}" for k, v in moved.items()),
                        hint="rebuild it against the current versions",
                        details={"workspace_id": ws, "kind": kind, "requires": dict(requires), "current": moved},
                    )
            if head is not None and head[2] == digest and head[1] == text:
                row = conn.execute(
                    f"SELECT {self._ART_COLS} FROM artifacts WHERE workspace_id = ? AND kind = ? AND version = ?",
                    (ws, kind, current),
                ).fetchone()
                return self._art(row, text, unchanged=True)
            if (seen[0] if seen else 0) == current:
                diff = pre_diff
            else:
                diff = self._diff_for(kind, head, text, digest)
            version = current + 1
            now = _now()
            conn.execute(
                "INSERT INTO artifacts(workspace_id, kind, version, text, sha256, size, author, reason, created_at, diff)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (ws, kind, version, text, digest, size, author, reason, now, diff),
            )
            conn.execute(
                "UPDATE workspaces SET updated_at = ?, source = COALESCE(source, ?) WHERE id = ?",
                (now, "code" if kind in CODE_KINDS else "pddl", ws),
            )
            return ArtifactVersion(
                workspace_id=ws,
                kind=kind,  # type: ignore[arg-type]
                version=version,
                text=text,
                sha256=digest,
                size=size,
                author=author,
                reason=reason,
                created_at=now,
                diff=diff,
            )

    def _check_commit(self, kind: object, text: object, author: object, reason: object) -> None:
        validate_kind(kind)
        _check_text("text", text, max_bytes=self.max_code_bytes if kind in CODE_KINDS else self.max_text_bytes)
        if not isinstance(author, str) or not _AUTHOR_RE.fullmatch(author):
            raise InvalidInput(
                f"invalid author {author!r}",
                hint="a short name such as 'client', 'domain_generator' or 'debugger' (letters, digits, _ . : @ / -)",
                details={"field": "author"},
            )
        _check_text("reason", reason, max_bytes=4 * MAX_REASON_CHARS)
        if len(reason) > MAX_REASON_CHARS:
            raise InvalidInput(f"reason is longer than {MAX_REASON_CHARS} characters", details={"field": "reason"})

    def create_with(self, artifacts: Sequence[tuple[str, str, str, str]], title: str | None = None,
                    *, domain_ref: tuple[str, int] | None = None) -> tuple[WorkspaceInfo, list[ArtifactVersion]]:
        """Create a workspace and commit version 1 of each ``(kind, text, author, reason)`` in one
        transaction: a submission that is stored gets a workspace, and a failure leaves nothing
        (no empty workspace). Kinds must be distinct; the source is set from the first kind.
        ``domain_ref`` ``(name, version)``: the shared domain its domain artifact was copied from."""
        if not artifacts:
            raise InvalidInput("create_with needs at least one artifact", details={"field": "artifacts"})
        kinds = [a[0] for a in artifacts]
        if len(set(kinds)) != len(kinds):
            raise InvalidInput(f"create_with got the same kind twice: {kinds}", details={"field": "artifacts"})
        for kind, text, author, reason in artifacts:
            self._check_commit(kind, text, author, reason)
        if domain_ref is not None:
            validate_domain_name(domain_ref[0])
            _check_int("domain version", domain_ref[1], minimum=1)
        info = self.create(title, source="code" if kinds[0] in CODE_KINDS else "pddl", _commit=artifacts,
                           _domain=domain_ref)
        return info, [self.artifact(info.id, k) for k in kinds]

    @staticmethod
    def _diff_for(kind: str, head: tuple[int, str, str] | None, text: str, digest: str) -> str | None:
        if head is None or head[2] == digest:
            return None
        return unified_diff(head[1], text, f"{kind} v{head[0]}", f"{kind} v{head[0] + 1}")

    def artifact(self, ws: str, kind: str, version: int | None = None) -> ArtifactVersion | None:
        """One version (default: the current one) with its text, or None if there is no such version."""
        validate_workspace_id(ws)
        validate_kind(kind)
        if version is not None:
            _check_int("version", version, minimum=1)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            if version is None:
                row = conn.execute(
                    f"SELECT {self._ART_COLS}, text FROM artifacts WHERE workspace_id = ? AND kind = ? "
                    "ORDER BY version DESC LIMIT 1",
                    (ws, kind),
                ).fetchone()
            else:
                row = conn.execute(
                    f"SELECT {self._ART_COLS}, text FROM artifacts WHERE workspace_id = ? AND kind = ? AND version = ?",
                    (ws, kind, version),
                ).fetchone()
            return None if row is None else self._art(row, row[9])

    def current(self, ws: str) -> dict[str, ArtifactVersion]:
        """The current version (text included) of every committed kind, read in one snapshot."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            rows = conn.execute(
                f"SELECT {self._ART_COLS}, text FROM artifacts a WHERE workspace_id = ? AND version = "
                "(SELECT MAX(version) FROM artifacts b WHERE b.workspace_id = a.workspace_id AND b.kind = a.kind)",
                (ws,),
            ).fetchall()
            found = {r[1]: self._art(r, r[9]) for r in rows}
            return {k: found[k] for k in ARTIFACT_KINDS if k in found}

    def history(
        self,
        ws: str,
        kind: str | None = None,
        *,
        include_text: bool = False,
        limit: int = MAX_LIMIT,
        offset: int = 0,
    ) -> list[ArtifactVersion]:
        """Committed versions, newest first, with their diffs (texts only if ``include_text``)."""
        validate_workspace_id(ws)
        if kind is not None:
            validate_kind(kind)
        limit, offset = self._limit(limit, offset)
        cols = self._ART_COLS + (", text" if include_text else "")
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            if kind is None:
                rows = conn.execute(
                    f"SELECT {cols} FROM artifacts WHERE workspace_id = ? ORDER BY id DESC LIMIT ? OFFSET ?",
                    (ws, limit, offset),
                ).fetchall()
            else:
                rows = conn.execute(
                    f"SELECT {cols} FROM artifacts WHERE workspace_id = ? AND kind = ? "
                    "ORDER BY version DESC LIMIT ? OFFSET ?",
                    (ws, kind, limit, offset),
                ).fetchall()
        return [self._art(r, r[9] if include_text else None) for r in rows]

    def current_versions(self, ws: str) -> dict[str, int]:
        """``{kind: current version}`` for every committed kind."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            return self._versions(conn, ws)

    # ------------------------------------------------------------------ builds and plans

    def record_build(self, ws: str, build: Mapping[str, Any] | BaseModel, sources: Mapping[str, int] | None = None) -> int:
        """Record a ModelBuild-like JSON object built from ``sources`` ({kind: version}); returns its id."""
        validate_workspace_id(ws)
        data, text = _to_json_dict("build", build, max_bytes=self.max_json_bytes)
        ok = data.get("ok")
        ok_int = None if not isinstance(ok, bool) else int(ok)
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            src = self._check_sources(conn, ws, sources)
            now = _now()
            build_id = self._db.insert(
                conn, "INSERT INTO builds(workspace_id, created_at, ok, data, sources) VALUES (?, ?, ?, ?, ?)",
                (ws, now, ok_int, text, json.dumps(src)),
            )
            self._touch(conn, ws, now)
            return build_id

    @staticmethod
    def _build(row: tuple) -> BuildRecord:
        return BuildRecord(
            id=row[0],
            workspace_id=row[1],
            created_at=row[2],
            ok=None if row[3] is None else bool(row[3]),
            build=json.loads(row[4]),
            sources=json.loads(row[5]),
        )

    def latest_build(self, ws: str) -> BuildRecord | None:
        """The most recently recorded build, or None."""
        builds = self.builds(ws, limit=1)
        return builds[0] if builds else None

    def builds(self, ws: str, limit: int = 20) -> list[BuildRecord]:
        """Recorded builds, newest first."""
        validate_workspace_id(ws)
        limit, _ = self._limit(limit)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            rows = conn.execute(
                "SELECT id, workspace_id, created_at, ok, data, sources FROM builds WHERE workspace_id = ? "
                "ORDER BY id DESC LIMIT ?",
                (ws, limit),
            ).fetchall()
        return [self._build(r) for r in rows]

    def record_plan(
        self,
        ws: str,
        result: Mapping[str, Any] | BaseModel,
        sources: Mapping[str, int] | None = None,
        origin: str = "code",
    ) -> int:
        """Record a SolveResult-like JSON object; ``origin`` is 'pddl' or 'code'; returns the plan id."""
        validate_workspace_id(ws)
        if origin not in ("code", "pddl"):
            raise InvalidInput(f"origin must be 'code' or 'pddl', not {origin!r}", details={"field": "origin"})
        data, text = _to_json_dict("result", result, max_bytes=self.max_json_bytes)
        status = data.get("status")
        status = status if isinstance(status, str) else None
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            src = self._check_sources(conn, ws, sources)
            now = _now()
            plan_id = self._db.insert(
                conn, "INSERT INTO plans(workspace_id, created_at, origin, status, data, sources) VALUES (?, ?, ?, ?, ?, ?)",
                (ws, now, origin, status, text, json.dumps(src)),
            )
            self._touch(conn, ws, now)
            return plan_id

    @staticmethod
    def _plan(row: tuple) -> PlanRecord:
        return PlanRecord(
            id=row[0],
            workspace_id=row[1],
            created_at=row[2],
            origin=row[3],
            status=row[4],
            result=json.loads(row[5]),
            sources=json.loads(row[6]),
        )

    def latest_plan(self, ws: str) -> PlanRecord | None:
        """The most recently recorded plan, or None."""
        plans = self.plans(ws, limit=1)
        return plans[0] if plans else None

    def plans(self, ws: str, limit: int = 20) -> list[PlanRecord]:
        """Recorded plans, newest first."""
        validate_workspace_id(ws)
        limit, _ = self._limit(limit)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            rows = conn.execute(
                "SELECT id, workspace_id, created_at, origin, status, data, sources FROM plans "
                "WHERE workspace_id = ? ORDER BY id DESC LIMIT ?",
                (ws, limit),
            ).fetchall()
        return [self._plan(r) for r in rows]

    # ------------------------------------------------------------------ call log

    def log_call(
        self,
        ws: str | None,
        tool: str,
        args_summary: Mapping[str, Any] | None = None,
        outcome: str = "ok",
        elapsed_s: float = 0.0,
    ) -> int:
        """Append a tool call to the log; returns its id.

        Lenient about the workspace (a log must not fail because the call it records failed): a
        malformed or unknown ``ws`` is logged without a workspace, its ``repr`` kept in
        ``args['_workspace']``.  Arguments are summarised (long strings/lists cut) and capped at
        ``max_args_bytes`` of JSON.
        """
        if not isinstance(tool, str) or not _TOOL_RE.fullmatch(tool):
            raise InvalidInput(f"invalid tool name {tool!r}", details={"field": "tool"})
        if not isinstance(outcome, str) or not _OUTCOME_RE.fullmatch(outcome):
            raise InvalidInput(f"invalid outcome {outcome!r} (use 'ok' or an error code)", details={"field": "outcome"})
        if isinstance(elapsed_s, bool) or not isinstance(elapsed_s, (int, float)) or not math.isfinite(elapsed_s) or elapsed_s < 0:
            raise InvalidInput(f"elapsed_s must be a finite number >= 0, got {elapsed_s!r}", details={"field": "elapsed_s"})
        if args_summary is None or isinstance(args_summary, Mapping):
            args = _summarize(dict(args_summary or {}))
        else:
            args = {"_value": _summarize(args_summary)}
        ws_id: str | None = None
        if ws is not None:
            if isinstance(ws, str) and WORKSPACE_ID_RE.fullmatch(ws) and len(ws) == 19:
                ws_id = ws
            else:
                args["_workspace"] = _summarize(repr(ws))[:100]
        text = json.dumps(args, ensure_ascii=False, separators=(",", ":"))
        if len(text.encode("utf-8")) > self.max_args_bytes:
            cut = self.max_args_bytes // 2
            text = json.dumps({"_truncated": text[:cut]}, ensure_ascii=False)
        with self._tx(write=True) as conn:
            if ws_id is not None and conn.execute("SELECT 1 FROM workspaces WHERE id = ? AND owner = ?",
                                                  (ws_id, self.owner)).fetchone() is None:
                args = json.loads(text)
                args["_workspace"] = "(deleted)" if self._was_deleted(conn, ws_id) else ws_id
                text = json.dumps(args, ensure_ascii=False, separators=(",", ":"))
                ws_id = None
            return self._db.insert(
                conn, "INSERT INTO calls(workspace_id, created_at, tool, args, outcome, elapsed_s, owner) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (ws_id, _now(), tool, text, outcome, float(elapsed_s), self.owner),
            )

    def calls(self, ws: str | None = None, limit: int = 50) -> list[CallRecord]:
        """Logged calls of one workspace (or of all, ``ws=None``), newest first."""
        limit, _ = self._limit(limit)
        with self._tx(write=False) as conn:
            if ws is None:
                rows = conn.execute(
                    "SELECT id, workspace_id, created_at, tool, args, outcome, elapsed_s FROM calls WHERE owner = ? "
                    "ORDER BY id DESC LIMIT ?",
                    (self.owner, limit),
                ).fetchall()
            else:
                validate_workspace_id(ws)
                self._require(conn, ws)
                rows = conn.execute(
                    "SELECT id, workspace_id, created_at, tool, args, outcome, elapsed_s FROM calls "
                    "WHERE workspace_id = ? ORDER BY id DESC LIMIT ?",
                    (ws, limit),
                ).fetchall()
        return [
            CallRecord(id=r[0], workspace_id=r[1], created_at=r[2], tool=r[3], args=json.loads(r[4]), outcome=r[5], elapsed_s=r[6])
            for r in rows
        ]

    # ------------------------------------------------------------------ state

    def get_state(self, ws: str) -> WorkspaceState:
        """The workspace's JSON state and its version (0 if never set)."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            row = conn.execute(
                "SELECT state, state_version, state_updated_at FROM workspaces WHERE id = ?", (ws,)
            ).fetchone()
        return WorkspaceState(workspace_id=ws, state=json.loads(row[0]), version=row[1], updated_at=row[2])

    def set_state(self, ws: str, state: Mapping[str, Any], base_version: int | None = None) -> WorkspaceState:
        """Replace the JSON state; with ``base_version``, raise Conflict unless it is the current version."""
        validate_workspace_id(ws)
        if base_version is not None:
            _check_int("base_version", base_version, minimum=0)
        data, text = _to_json_dict("state", state, max_bytes=self.max_state_bytes)
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            current = conn.execute("SELECT state_version FROM workspaces WHERE id = ?", (ws,)).fetchone()[0]
            if base_version is not None and base_version != current:
                raise Conflict(
                    f"state of workspace {ws} is at version {current}, not {base_version}",
                    hint=f"re-read the state (version {current}) and apply the change to it",
                    details={"workspace_id": ws, "current_version": current, "base_version": base_version},
                )
            now = _now()
            conn.execute(
                "UPDATE workspaces SET state = ?, state_version = ?, state_updated_at = ?, updated_at = ? WHERE id = ?",
                (text, current + 1, now, now, ws),
            )
        return WorkspaceState(workspace_id=ws, state=data, version=current + 1, updated_at=now)
