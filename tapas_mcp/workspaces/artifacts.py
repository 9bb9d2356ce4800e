"""Versioned artifacts in the workspace store (a mixin of
:class:`~tapas_mcp.workspaces.store.WorkspaceStore`): commits (``base_version`` and ``requires=``
checked in the write transaction, the diff computed outside the write lock), the first versions of a
new workspace, and the reads of versions and histories."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from tapas_mcp.errors import Conflict, InvalidInput
from tapas_mcp.workspaces.checks import (
    MAX_REASON_CHARS,
    _check_int,
    _check_text,
    _now,
    sha256_text,
    unified_diff,
    validate_workspace_id,
)
from tapas_mcp.workspaces.domains import validate_domain_name
from tapas_mcp.workspaces.models import ARTIFACT_KINDS, CODE_KINDS, ArtifactVersion, WorkspaceInfo
from tapas_mcp.workspaces.schema import _AUTHOR_RE, MAX_LIMIT, validate_kind

__all__ = ["Artifacts"]


class Artifacts:
    """The artifact methods of the store (they use its transactions and its owner check)."""

    @staticmethod
    def _versions(conn: Any, ws: str) -> dict[str, int]:
        rows = conn.execute(
            "SELECT kind, MAX(version) FROM artifacts WHERE workspace_id = ? GROUP BY kind", (ws,)
        ).fetchall()
        found = {k: v for k, v in rows}
        return {k: found[k] for k in ARTIFACT_KINDS if k in found}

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

