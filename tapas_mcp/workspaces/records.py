"""What the workspace store records beside the artifacts (a mixin of
:class:`~tapas_mcp.workspaces.store.WorkspaceStore`): builds and plans (with the artifact versions
they were made from), the tool-call log, and the workspace's versioned JSON state."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from tapas_mcp.errors import Conflict, InvalidInput
from tapas_mcp.workspaces.checks import WORKSPACE_ID_RE, _check_int, _now, validate_workspace_id
from tapas_mcp.workspaces.models import ARTIFACT_KINDS, BuildRecord, CallRecord, PlanRecord, WorkspaceState
from tapas_mcp.workspaces.schema import _OUTCOME_RE, _TOOL_RE, _summarize, _to_json_dict, validate_kind

__all__ = ["Records"]


class Records:
    """The build, plan, call-log and state methods of the store (they use its transactions and its
    owner check)."""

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

