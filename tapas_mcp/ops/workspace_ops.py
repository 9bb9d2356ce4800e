"""Workspace lifecycle: delete one workspace, expire idle ones (``tapas-mcp gc``), and the
provisional workspace of a first submission.

* :func:`delete_workspace` (the ``delete_workspace`` tool): one store transaction removes the
  workspace and every row keyed by it (versions, builds, plans, leases, call log, the agents' state
  and short-term memory); then its storyboard folder goes. Refused (``busy``) while an execute_plan
  holds a lease on it, in this process or another one sharing the database. An unknown or
  malformed id is ``not_found``. Procedural memories (store_memory) are not tied to a workspace:
  they are lessons for every later task and stay.
* :func:`gc`: the workspaces not updated for ``older_than_s`` seconds, by default only those
  without a committed version (abandoned first attempts, unanswered questions); with
  ``include_accepted`` also those with versions. Each one is deleted like :func:`delete_workspace`,
  on the condition (checked in its transaction) that it was not updated meanwhile; in-use ones are
  skipped. It runs over every owner's workspaces (each deleted through its owner's view of the
  store). Storyboard folders of workspaces that no longer exist (for any owner) are removed too.
* :func:`discard_unused`: a workspace a call created for a first submission that was rejected is
  removed again (the call then answers ``workspace: null, created_workspace: false``).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from tapas_mcp.errors import Busy, Conflict, InvalidInput, NotFound, TapasError
from tapas_mcp.ops.models import _Out
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.workspaces.store import WORKSPACE_ID_RE

__all__ = ["WorkspaceDeleted", "GCEntry", "GCReport", "delete_workspace", "gc", "parse_duration", "discard_unused",
           "undo_if_failed"]

log = logging.getLogger(__name__)

_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}
_DURATION_RE = re.compile(r"(\d+(?:\.\d+)?)([smhdw])")


class WorkspaceDeleted(_Out):
    """A deleted workspace (the id is gone from the store, the storyboard folder and every listing)."""

    deleted: str
    removed: dict[str, int] = Field(default_factory=dict)  # rows per table
    storyboard_files: int = 0


class GCEntry(_Out):
    id: str
    title: str | None = None
    updated_at: str
    versions: dict[str, int] = Field(default_factory=dict)
    result: Literal["deleted", "would_delete", "skipped"]
    reason: str | None = Field(default=None, description="why it was skipped")


class GCReport(_Out):
    dry_run: bool
    cutoff: str = Field(description="workspaces last updated before this time were candidates")
    include_accepted: bool
    entries: list[GCEntry] = Field(default_factory=list)
    orphan_storyboards: list[str] = Field(default_factory=list,
                                          description="storyboard folders of workspaces that no longer exist")

    @property
    def deleted(self) -> list[str]:
        return [e.id for e in self.entries if e.result == "deleted"]


def _not_found(workspace: object, exc: TapasError) -> NotFound:
    shown = repr(workspace) if len(repr(workspace)) <= 60 else repr(workspace)[:57] + "..."
    why = " (malformed id)" if isinstance(exc, InvalidInput) else " (it was deleted)" if exc.details.get("deleted") else ""
    return NotFound(f"there is no workspace {shown}{why}",
                    hint="list the workspaces with the resource tapas://workspaces",
                    details={"workspace_id": workspace if isinstance(workspace, str) and len(workspace) <= 64 else None})


def _delete(store: Any, home: Path, workspace: str, **conditions: Any) -> WorkspaceDeleted:
    # lazy: storyboard loads numpy (~150 ms); not every caller of workspace_ops draws
    from tapas_mcp.ops.storyboard import remove_storyboards

    removed = store.delete(workspace, **conditions)  # one transaction; raises before anything is gone
    try:
        files = remove_storyboards(home, workspace)
    except OSError as exc:  # the store is clean; gc removes the orphan folder later
        log.warning("storyboard folder of deleted workspace %s not removed: %s", workspace, exc)
        files = 0
    return WorkspaceDeleted(deleted=workspace, removed=removed, storyboard_files=files)


def delete_workspace(rt: Runtime, workspace: str) -> WorkspaceDeleted:
    """Delete ``workspace`` and everything keyed by it (see the module docstring)."""
    try:
        return _delete(rt.store, Path(rt.settings.home), workspace)
    except (InvalidInput, NotFound) as exc:
        raise _not_found(workspace, exc) from None


def parse_duration(text: str) -> float:
    """Seconds in ``text``: a number and a unit (s, m, h, d, w), several in a row (``1d12h``)."""
    if not isinstance(text, str) or not text.strip():
        raise InvalidInput("a duration is a number with a unit: 30s, 15m, 12h, 7d, 2w (or 1d12h)")
    t = text.strip().lower()
    pos, total = 0, 0.0
    for m in _DURATION_RE.finditer(t):
        if m.start() != pos:
            break
        total += float(m.group(1)) * _UNITS[m.group(2)]
        pos = m.end()
    if pos != len(t) or pos == 0:
        raise InvalidInput(f"invalid duration {text!r}",
                           hint="a number with a unit: 30s, 15m, 12h, 7d, 2w (or combined: 1d12h)")
    return total


def gc(store: Any, home: str | Path, older_than_s: float, *, include_accepted: bool = False, dry_run: bool = False,
       now: datetime | None = None, limit: int = 1000) -> GCReport:
    """Delete the workspaces idle for ``older_than_s`` seconds (see the module docstring)."""
    if not isinstance(older_than_s, (int, float)) or older_than_s < 0:
        raise InvalidInput(f"older_than must be a duration >= 0, got {older_than_s!r}")
    cutoff = ((now or datetime.now(timezone.utc)) - timedelta(seconds=float(older_than_s))).isoformat(
        timespec="microseconds")
    report = GCReport(dry_run=dry_run, cutoff=cutoff, include_accepted=include_accepted)
    views = [store.for_owner(owner) for owner in store.owners()]  # every owner's workspaces, each through its view
    for view, info in [(v, i) for v in views for i in v.idle(cutoff, include_accepted=include_accepted, limit=limit)]:
        entry = GCEntry(id=info.id, title=info.title, updated_at=info.updated_at, versions=info.versions,
                        result="would_delete")
        if not dry_run:
            try:
                _delete(view, Path(home), info.id, updated_before=cutoff, only_if_empty=not include_accepted)
                entry.result = "deleted"
            except (Busy, Conflict) as exc:  # in use, or used since it was listed
                entry.result, entry.reason = "skipped", exc.message
            except NotFound:  # deleted meanwhile
                continue
        report.entries.append(entry)
    report.orphan_storyboards = _orphan_storyboards(store, Path(home), dry_run)
    return report


def _orphan_storyboards(store: Any, home: Path, dry_run: bool) -> list[str]:
    """The storyboard folders whose workspace no longer exists for any owner (removed unless ``dry_run``)."""
    views = [store.for_owner(owner) for owner in store.owners()]
    from tapas_mcp.ops.storyboard import remove_storyboards, storyboards_root  # lazy: as in _delete

    root = storyboards_root(home)
    if not root.is_dir():
        return []
    orphans = []
    for entry in sorted(root.iterdir()):
        if not WORKSPACE_ID_RE.fullmatch(entry.name) or any(v.exists(entry.name) for v in views):
            continue
        orphans.append(entry.name)
        if not dry_run:
            try:
                remove_storyboards(home, entry.name)
            except OSError as exc:
                log.warning("orphan storyboard folder %s not removed: %s", entry, exc)
    return orphans


def discard_unused(rt: Runtime, workspace: str, *, pending: bool = False) -> bool:
    """Remove ``workspace``, which this call created, when nothing was accepted into it (no
    committed version but the domain copied from a shared domain) and no question waits for an
    answer (``pending``); True when removed."""
    if pending:
        return False
    try:
        rt.store.delete(workspace, only_if_empty=True)
    except Conflict:  # versions were committed: only the domain copied from a shared domain counts as none
        try:
            if rt.store.domain_link(workspace) is None or rt.store.current_versions(workspace) not in (
                    {"domain": 1}, {"domain_pddl": 1}):
                return False
            rt.store.delete(workspace)
        except TapasError as exc:
            log.debug("workspace %s kept: %s", workspace, exc)
            return False
    except TapasError as exc:  # it is in use or already gone: keep it as it is
        log.debug("workspace %s kept: %s", workspace, exc)
        return False
    return True


@contextmanager
def undo_if_failed(rt: Runtime, workspace: str, created: bool) -> Iterator[None]:
    """Delete ``workspace`` when the block raises and this call ``created`` it: the caller never
    learns the id of a workspace whose call failed, so it must not stay behind."""
    try:
        yield
    except BaseException:
        if created:
            try:
                rt.store.delete(workspace)
            except TapasError as exc:  # pragma: no cover - the store itself failed
                log.warning("workspace %s of a failed call not removed: %s", workspace, exc)
        raise
