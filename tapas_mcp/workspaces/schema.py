"""The workspace store's schema and the checks and helpers its parts share: the ordered
:data:`MIGRATIONS` (applied by :class:`~tapas_mcp.workspaces.store.WorkspaceStore` at open time, in
one transaction), the size caps, id and name checks, the JSON and call-log helpers, and
:func:`open_backend` (SQLite file or PostgreSQL URL)."""

from __future__ import annotations

import base64
import json
import math
import os
import re
import secrets
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from tapas_mcp.config import DEFAULT_OWNER, OWNER_RE
from tapas_mcp.errors import ConfigError, InvalidInput
from tapas_mcp.workspaces.backend import Backend, SqliteBackend, is_postgres_url
from tapas_mcp.workspaces.domains import DOMAIN_MIGRATION
from tapas_mcp.workspaces.models import ARTIFACT_KINDS
from tapas_mcp.workspaces.postgres import PostgresBackend

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "new_workspace_id", "validate_owner", "validate_kind", "open_backend"]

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


def open_backend(target: str | os.PathLike[str], *, busy_timeout_s: float, max_idle: int) -> Backend:
    """A ``postgresql://`` URL opens :class:`~tapas_mcp.workspaces.postgres.PostgresBackend` (the
    optional extra ``postgres``); anything else is the path of a SQLite file."""
    if is_postgres_url(target):
        return PostgresBackend(str(target), busy_timeout_s=busy_timeout_s, max_size=max_idle)
    if isinstance(target, str) and "://" in target:
        raise ConfigError(f"unsupported workspace database URL scheme {target.split('://', 1)[0]!r}",
                          hint="use postgresql://USER:PASSWORD@HOST:PORT/DB, or unset db_url for the "
                               "embedded SQLite file")
    return SqliteBackend(target, busy_timeout_s=busy_timeout_s, max_idle=max_idle)
