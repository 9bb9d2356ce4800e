"""Leases in the workspace store (a mixin of :class:`~tapas_mcp.workspaces.store.WorkspaceStore`).

* :meth:`Leases.lease`: a long operation (execute_plan) holds a lease on its workspace, and
  :meth:`~tapas_mcp.workspaces.store.WorkspaceStore.delete` refuses while a live one exists;
* :meth:`Leases.world_lease`: one execute_plan per world id across every runtime and replica over
  the database.
A lease whose process died (same host, pid gone) or that is older than its bound is stale.
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timedelta, timezone
from typing import Any

from tapas_mcp.errors import Busy, InvalidInput, TapasError
from tapas_mcp.workspaces.checks import _now, validate_workspace_id
from tapas_mcp.workspaces.schema import _TOOL_RE

__all__ = ["Leases", "LEASE_MAX_AGE_S", "WORLD_LEASE_MAX_AGE_S", "WORLD_LEASE_RENEW_S"]

log = logging.getLogger("tapas_mcp.workspaces.store")

#: a lease older than this is stale whatever its process (executions are bounded far below it)
LEASE_MAX_AGE_S = 12 * 3600
#: a world lease not renewed for this long is stale whatever its process (its holder renews it
#: every :data:`WORLD_LEASE_RENEW_S` while it runs, so only a dead holder on another host ages)
WORLD_LEASE_MAX_AGE_S = 120.0
WORLD_LEASE_RENEW_S = 20.0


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


def _stale(host: str, pid: int, stamp: str, max_age_s: float) -> bool:
    """The one staleness rule of both lease kinds: its process died (same host, pid gone), or its
    time ``stamp`` (ISO, UTC) is older than ``max_age_s``."""
    oldest = (datetime.now(timezone.utc) - timedelta(seconds=max_age_s)).isoformat(timespec="microseconds")
    return (host == socket.gethostname() and not _pid_alive(pid)) or stamp < oldest


def _check_holder(holder: Any) -> None:
    if not isinstance(holder, str) or not _TOOL_RE.fullmatch(holder):
        raise InvalidInput(f"invalid lease holder {holder!r}", details={"field": "holder"})


class Leases:
    """The lease methods of the store (they use its transactions and its owner check)."""

    @contextmanager
    def lease(self, ws: str, holder: str) -> Iterator[int]:
        """Hold a lease on ``ws`` while the block runs (NotFound if the workspace does not exist):
        :meth:`delete` refuses meanwhile, in this process and in any other sharing the database.
        A lease left by a process that died is stale (same host, its pid gone) and ignored."""
        validate_workspace_id(ws)
        _check_holder(holder)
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
        _check_holder(holder)
        token = f"{self.replica}:{secrets.token_hex(4)}"
        here, pid = socket.gethostname(), os.getpid()
        with self._tx(write=True) as conn:
            row = conn.execute("SELECT token, host, pid, renewed_at FROM world_leases WHERE world = ?",
                               (world,)).fetchone()
            if row is not None:
                if not _stale(row[1], row[2], row[3], WORLD_LEASE_MAX_AGE_S):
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
        rows = conn.execute("SELECT id, holder, host, pid, created_at FROM leases WHERE workspace_id = ?",
                            (ws,)).fetchall()
        return [(holder, lease_id) for lease_id, holder, host, pid, created in rows
                if not _stale(host, pid, created, LEASE_MAX_AGE_S)]

