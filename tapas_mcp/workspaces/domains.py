"""Shared domains in the workspace store: a domain published under a name, with numbered versions.

Each name has versions 1, 2, … (one row each in ``shared_domains``): the domain text (UP code as a
workspace stores its ``domain`` artifact, or PDDL for ``domain_pddl``), its description, the origin
workspace (and that workspace's artifact version), author, reason, the base version it was made
from, the unified diff to that base, a status (``accepted`` | ``proposed`` | ``rejected``, with a
reason) and the report of the checks it passed or failed. The *head* of a name is its newest
accepted version.

Owners: shared domains are shared by every owner (any client may read, start from and propose to
any name); each version records the owner of its author (column ``owner``), and the origin workspace
of a version is named only to that owner (to others it is ``None``: no workspace id of another owner
is ever shown). The workspaces on a name (:meth:`SharedDomains.domain_users`, the counts of
:meth:`SharedDomains.domains`) are the viewing owner's only.

A workspace started from a shared domain has one row in ``workspace_domains``: the name, the
version it started from and the version it is on now.

Concurrency: a version is written only on top of the head of its name, checked inside the write
transaction (``BEGIN IMMEDIATE``), and so is an acceptance: of two changes based on version 1 one
becomes the next version and the other raises :class:`~tapas_mcp.errors.Conflict` naming the winner
(its version, origin workspace and author); nothing is lost or overwritten. (On PostgreSQL the
write transaction takes the same one-writer lock: :mod:`tapas_mcp.workspaces.postgres`.)
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any

from tapas_mcp.errors import Conflict, InvalidInput, NotFound
from tapas_mcp.workspaces.checks import (
    MAX_REASON_CHARS,
    _check_int,
    _check_text,
    _now,
    sha256_text,
    unified_diff,
    validate_workspace_id,
)
from tapas_mcp.workspaces.models import DomainLink, SharedDomainInfo, SharedDomainVersion

__all__ = ["DOMAIN_NAME_RE", "DOMAIN_MIGRATION", "DOMAIN_KINDS", "SharedDomains", "validate_domain_name"]

#: lowercase letters, digits, ``_`` and ``-``; starts with a letter or digit; at most 64 characters
DOMAIN_NAME_RE = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")
DOMAIN_KINDS = ("domain", "domain_pddl")
STATUSES = ("accepted", "proposed", "rejected")
MAX_DESCRIPTION_CHARS = 100_000
MAX_CHECKS_BYTES = 200_000

DOMAIN_MIGRATION: list[str] = [
    # origin_workspace has no foreign key: the versions outlive the workspace (delete blanks the id)
    """CREATE TABLE shared_domains (
        id               INTEGER PRIMARY KEY AUTOINCREMENT,
        name             TEXT NOT NULL,
        version          INTEGER NOT NULL CHECK (version >= 1),
        kind             TEXT NOT NULL CHECK (kind IN ('domain', 'domain_pddl')),
        text             TEXT NOT NULL,
        sha256           TEXT NOT NULL,
        size             INTEGER NOT NULL,
        description      TEXT NOT NULL DEFAULT '',
        origin_workspace TEXT,
        origin_version   INTEGER,
        author           TEXT NOT NULL,
        reason           TEXT NOT NULL DEFAULT '',
        base_version     INTEGER,
        diff             TEXT,
        status           TEXT NOT NULL CHECK (status IN ('accepted', 'proposed', 'rejected')),
        status_reason    TEXT NOT NULL DEFAULT '',
        checks           TEXT NOT NULL DEFAULT '{}',
        created_at       TEXT NOT NULL,
        decided_at       TEXT,
        UNIQUE (name, version)
    )""",
    """CREATE TABLE workspace_domains (
        workspace_id     TEXT PRIMARY KEY REFERENCES workspaces(id) ON DELETE CASCADE,
        name             TEXT NOT NULL,
        started_version  INTEGER NOT NULL,
        version          INTEGER NOT NULL
    )""",
    "CREATE INDEX workspace_domains_name ON workspace_domains(name)",
]


def validate_domain_name(name: object) -> str:
    """Return ``name`` if it is a well-formed shared-domain name, else raise :class:`InvalidInput`."""
    if not isinstance(name, str) or not DOMAIN_NAME_RE.fullmatch(name):
        shown = repr(name) if len(repr(name)) <= 60 else repr(name)[:57] + "..."
        raise InvalidInput(f"malformed shared-domain name {shown}",
                           hint="1-64 characters: lowercase letters, digits, '_' and '-', e.g. 'barman'",
                           details={"field": "name"})
    return name


_COLS = ("name, version, kind, sha256, size, origin_workspace, origin_version, author, reason, base_version, diff, "
         "status, status_reason, checks, created_at, decided_at, description")


def _version(row: tuple, text: str | None, viewer: str) -> SharedDomainVersion:
    """The version as ``viewer`` (an owner) sees it: the origin workspace only when it is theirs."""
    return SharedDomainVersion(
        name=row[0], version=row[1], kind=row[2], sha256=row[3], size=row[4], origin_workspace=_origin(row, viewer),
        origin_version=row[6], author=row[7], reason=row[8], base_version=row[9], diff=row[10], status=row[11],
        status_reason=row[12], checks=json.loads(row[13] or "{}"), created_at=row[14], decided_at=row[15],
        description=row[16], text=text)


def _origin(row: tuple, viewer: str) -> str | None:
    """A version's origin workspace id for ``viewer``: another owner's workspace is not named (no
    existence leak); its author and the version itself stay visible to every owner."""
    return row[5] if row[18] == viewer else None


class SharedDomains:
    """The shared-domain methods of :class:`~tapas_mcp.workspaces.store.WorkspaceStore` (a mixin:
    it uses the store's transactions; the input checks both use are in :mod:`tapas_mcp.workspaces.checks`)."""

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _domain_head(conn: Any, name: str) -> tuple | None:
        return conn.execute(f"SELECT {_COLS}, text, owner FROM shared_domains WHERE name = ? AND status = 'accepted' "
                            "ORDER BY version DESC LIMIT 1", (name,)).fetchone()

    @staticmethod
    def _domain_row(conn: Any, name: str, version: int) -> tuple | None:
        return conn.execute(f"SELECT {_COLS}, text, owner FROM shared_domains WHERE name = ? AND version = ?",
                            (name, version)).fetchone()

    def _winner(self, head: tuple) -> dict[str, Any]:
        return {"version": head[1], "origin_workspace": _origin(head, self.owner), "author": head[7],
                "reason": head[8][:200]}

    def _stale(self, name: str, base: int, head: tuple, what: str) -> Conflict:
        win = self._winner(head)
        by = f" from workspace {win['origin_workspace']}" if win["origin_workspace"] else ""
        return Conflict(
            f"{what} on version {base} of shared domain {name!r}, but version {head[1]}{by} "
            f"(by {win['author']}) was accepted meanwhile",
            hint=f"re-base the change on {name}@{head[1]} (start a workspace from it) and propose it again",
            details={"name": name, "base_version": base, "head": head[1], "winner": win})

    def _check_domain_text(self, kind: object, text: object, author: object, reason: object,
                           description: object) -> None:
        """The checks of an artifact commit (kind, size cap, author, reason) plus the description's."""
        if kind not in DOMAIN_KINDS:
            raise InvalidInput(f"a shared domain is UP 'domain' code or 'domain_pddl', not {kind!r}",
                               details={"field": "kind"})
        self._check_commit(kind, text, author, reason)
        if not text.strip():
            raise InvalidInput("the domain text is empty", details={"field": "text"})
        _check_text("description", description, max_bytes=4 * MAX_DESCRIPTION_CHARS)
        if len(description) > MAX_DESCRIPTION_CHARS:
            raise InvalidInput(f"description is longer than {MAX_DESCRIPTION_CHARS} characters",
                               details={"field": "description"})

    # ------------------------------------------------------------------ writes

    def add_domain_version(
        self,
        name: str,
        kind: str,
        text: str,
        *,
        author: str,
        reason: str = "",
        description: str = "",
        base_version: int | None = None,
        status: str = "accepted",
        status_reason: str = "",
        origin_workspace: str | None = None,
        origin_version: int | None = None,
        checks: Mapping[str, Any] | None = None,
    ) -> SharedDomainVersion:
        """Write the next version of ``name`` (``base_version=None``: version 1 of a new name).

        ``accepted`` and ``proposed`` versions must be based on the head (checked in the write
        transaction: :class:`Conflict` names the winner otherwise); a ``rejected`` one is recorded
        whatever its base. An accepted version moves its origin workspace onto it."""
        validate_domain_name(name)
        self._check_domain_text(kind, text, author, reason, description)
        if status not in STATUSES:
            raise InvalidInput(f"status must be one of {', '.join(STATUSES)}", details={"field": "status"})
        if base_version is not None:
            _check_int("base_version", base_version, minimum=1)
        if origin_workspace is not None:
            validate_workspace_id(origin_workspace)
        checks_text = json.dumps(dict(checks or {}), ensure_ascii=False, separators=(",", ":"))
        if len(checks_text.encode("utf-8")) > MAX_CHECKS_BYTES:
            checks_text = json.dumps({"truncated": True, "summary": str((checks or {}).get("summary", ""))[:2000]})
        digest, size = sha256_text(text), len(text.encode("utf-8"))
        with self._tx(write=True) as conn:
            top = conn.execute("SELECT MAX(version), MIN(kind) FROM shared_domains WHERE name = ?", (name,)).fetchone()
            if base_version is None:
                if top[0] is not None:
                    head = self._domain_head(conn, name)
                    raise Conflict(f"shared domain {name!r} exists (head version {head[1] if head else '?'})",
                                   hint="choose another name, or start a workspace from it (domain_ref) and change "
                                        "it there: its changes are proposed as the next version",
                                   details={"name": name, "head": head[1] if head else None})
                diff, version = None, 1
            else:
                if top[0] is None:
                    raise NotFound(f"there is no shared domain {name!r}", details={"name": name})
                if top[1] != kind:
                    raise InvalidInput(f"shared domain {name!r} holds {top[1]}, not {kind}", details={"field": "kind"})
                base = self._domain_row(conn, name, base_version)
                if base is None:
                    raise NotFound(f"shared domain {name!r} has no version {base_version}",
                                   details={"name": name, "base_version": base_version})
                head = self._domain_head(conn, name)
                if status != "rejected" and head is not None and head[1] != base_version:
                    raise self._stale(name, base_version, head, f"this change is based")
                diff = unified_diff(base[17], text, f"{name} v{base_version}", f"{name} v{top[0] + 1}")
                version = top[0] + 1
            now = _now()
            conn.execute(
                f"INSERT INTO shared_domains({_COLS}, text, owner) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (name, version, kind, digest, size, origin_workspace, origin_version, author, reason, base_version,
                 diff, status, status_reason, checks_text, now, now if status != "proposed" else None, description,
                 text, self.owner))
            if status == "accepted" and origin_workspace is not None:
                conn.execute("UPDATE workspace_domains SET version = ? WHERE workspace_id = ? AND name = ?",
                             (version, origin_workspace, name))
            return _version(self._domain_row(conn, name, version), text, self.owner)

    def decide_domain_version(self, name: str, version: int, accept: bool, reason: str = "",
                              checks: Mapping[str, Any] | None = None) -> SharedDomainVersion:
        """Accept or reject a ``proposed`` version. Accepting needs its base to be the head (checked
        in the transaction; :class:`Conflict` names the winner) and moves its origin workspace onto it."""
        validate_domain_name(name)
        _check_int("version", version, minimum=1)
        if not isinstance(reason, str) or len(reason) > MAX_REASON_CHARS:
            raise InvalidInput(f"reason must be a string of at most {MAX_REASON_CHARS} characters")
        with self._tx(write=True) as conn:
            row = self._domain_row(conn, name, version)
            if row is None:
                raise self._unknown_version(conn, name, version)
            if row[11] != "proposed":
                raise Conflict(f"version {version} of shared domain {name!r} is {row[11]}, not proposed",
                               details={"name": name, "version": version, "status": row[11]})
            head = self._domain_head(conn, name)
            if accept and head is not None and head[1] != row[9]:
                raise self._stale(name, row[9], head, f"version {version} is based")
            merged = {**json.loads(row[13] or "{}"), **dict(checks or {})}
            conn.execute("UPDATE shared_domains SET status = ?, status_reason = ?, decided_at = ?, checks = ? "
                         "WHERE name = ? AND version = ?",
                         ("accepted" if accept else "rejected", reason, _now(),
                          json.dumps(merged, ensure_ascii=False, separators=(",", ":")), name, version))
            if accept and row[5] is not None:
                conn.execute("UPDATE workspace_domains SET version = ? WHERE workspace_id = ? AND name = ?",
                             (version, row[5], name))
            return _version(self._domain_row(conn, name, version), row[17], self.owner)

    def link_domain(self, conn: Any, ws: str, name: str, version: int) -> None:
        """Record (inside the caller's transaction) that ``ws`` starts from ``name@version``."""
        conn.execute("INSERT INTO workspace_domains(workspace_id, name, started_version, version) VALUES (?, ?, ?, ?)",
                     (ws, name, version, version))

    def relink_domain(self, ws: str, name: str, version: int) -> None:
        """Put ``ws`` on ``name@version`` (started there), replacing any earlier link (publishing)."""
        validate_workspace_id(ws)
        validate_domain_name(name)
        _check_int("version", version, minimum=1)
        with self._tx(write=True) as conn:
            self._require(conn, ws)
            conn.execute("DELETE FROM workspace_domains WHERE workspace_id = ?", (ws,))
            self.link_domain(conn, ws, name, version)

    # ------------------------------------------------------------------ reads

    def _unknown_version(self, conn: Any, name: str, version: int | None) -> NotFound:
        known = [r[0] for r in conn.execute("SELECT version FROM shared_domains WHERE name = ? ORDER BY version",
                                            (name,)).fetchall()]
        if not known:
            names = [r[0] for r in conn.execute("SELECT DISTINCT name FROM shared_domains ORDER BY name LIMIT 50")]
            return NotFound(f"there is no shared domain {name!r}",
                            hint=("known names: " + ", ".join(names)) if names else "publish one with publish_domain",
                            details={"name": name, "known_names": names})
        accepted = [r[0] for r in conn.execute("SELECT version FROM shared_domains WHERE name = ? AND "
                                               "status = 'accepted' ORDER BY version", (name,)).fetchall()]
        return NotFound(f"shared domain {name!r} has no " + (f"version {version}" if version else "accepted version"),
                        hint=f"its versions: {', '.join(map(str, known))} (accepted: "
                             f"{', '.join(map(str, accepted)) or 'none'})",
                        details={"name": name, "versions": known, "accepted": accepted})

    def domain_version(self, name: str, version: int | None = None, *, accepted_only: bool = False
                       ) -> SharedDomainVersion:
        """One version of ``name`` with its text (default: the head); NotFound lists what exists."""
        validate_domain_name(name)
        if version is not None:
            _check_int("version", version, minimum=1)
        with self._tx(write=False) as conn:
            row = self._domain_head(conn, name) if version is None else self._domain_row(conn, name, version)
            if row is None or (accepted_only and row[11] != "accepted"):
                raise self._unknown_version(conn, name, version)
            return _version(row, row[17], self.owner)

    def domain_versions(self, name: str, *, include_text: bool = False) -> list[SharedDomainVersion]:
        """Every version of ``name``, oldest first (NotFound if there is none)."""
        validate_domain_name(name)
        with self._tx(write=False) as conn:
            rows = conn.execute(f"SELECT {_COLS}, text, owner FROM shared_domains WHERE name = ? ORDER BY version",
                                (name,)).fetchall()
            if not rows:
                raise self._unknown_version(conn, name, None)
        return [_version(r, r[17] if include_text else None, self.owner) for r in rows]

    def domains(self, limit: int = 200) -> list[SharedDomainInfo]:
        """One summary per shared-domain name (head, counts per status, workspaces on it)."""
        limit, _ = self._limit(limit)
        with self._tx(write=False) as conn:
            rows = conn.execute(
                "SELECT name, MIN(kind), MAX(CASE WHEN status = 'accepted' THEN version END), COUNT(*), "
                "SUM(CASE WHEN status = 'proposed' THEN 1 ELSE 0 END), SUM(CASE WHEN status = 'rejected' THEN 1 ELSE 0 END), "
                "MAX(created_at) FROM shared_domains "
                "GROUP BY name ORDER BY name LIMIT ?", (limit,)).fetchall()
            users = dict(conn.execute("SELECT d.name, COUNT(*) FROM workspace_domains d JOIN workspaces w ON "
                                      "w.id = d.workspace_id WHERE w.owner = ? GROUP BY d.name",
                                      (self.owner,)).fetchall())
        return [SharedDomainInfo(name=r[0], kind=r[1], head=r[2], versions=r[3], proposed=r[4] or 0,
                                 rejected=r[5] or 0, updated_at=r[6], workspaces=users.get(r[0], 0)) for r in rows]

    def domain_link(self, ws: str) -> DomainLink | None:
        """Which shared domain ``ws`` started from and which version it is on now (None: none;
        NotFound when ``ws`` is not this owner's)."""
        validate_workspace_id(ws)
        with self._tx(write=False) as conn:
            self._require(conn, ws)
            row = conn.execute("SELECT name, started_version, version FROM workspace_domains WHERE workspace_id = ?",
                               (ws,)).fetchone()
        return None if row is None else DomainLink(name=row[0], started_version=row[1], version=row[2])

    def domain_users(self, name: str) -> list[tuple[str, DomainLink]]:
        """``(workspace id, link)`` of every workspace started from ``name``, oldest first."""
        validate_domain_name(name)
        with self._tx(write=False) as conn:
            rows = conn.execute("SELECT d.workspace_id, d.name, d.started_version, d.version FROM workspace_domains d "
                                "JOIN workspaces w ON w.id = d.workspace_id WHERE d.name = ? AND w.owner = ? "
                                f"ORDER BY w.created_at, w.{self._db.rowid}", (name, self.owner)).fetchall()
        return [(r[0], DomainLink(name=r[1], started_version=r[2], version=r[3])) for r in rows]
