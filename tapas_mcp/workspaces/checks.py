"""The input checks and small helpers the workspace store and its shared domains both use
(:mod:`tapas_mcp.workspaces.store`, :mod:`tapas_mcp.workspaces.domains`): workspace ids, integers and
texts checked before they reach SQL, UTC timestamps, SHA-256 and unified diffs. Every bad value
raises :class:`~tapas_mcp.errors.InvalidInput` naming its field.
"""

from __future__ import annotations

import difflib
import hashlib
import re
from datetime import datetime, timezone

from tapas_mcp.errors import InvalidInput

__all__ = ["WORKSPACE_ID_RE", "MAX_REASON_CHARS", "DEFAULT_MAX_DIFF_BYTES", "validate_workspace_id",
           "sha256_text", "unified_diff"]

WORKSPACE_ID_RE = re.compile(r"ws-[a-z2-7]{16}")
DEFAULT_MAX_DIFF_BYTES = 1_000_000
MAX_REASON_CHARS = 4_000


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def validate_workspace_id(ws: object) -> str:
    """Return ``ws`` if it is a well-formed workspace id, else raise :class:`InvalidInput`.

    The check is a full-string match on ASCII ``[a-z2-7]`` so no separator, dot, percent
    escape, NUL, newline or non-ASCII character can ever get through.
    """
    if not isinstance(ws, str) or len(ws) != 19 or not WORKSPACE_ID_RE.fullmatch(ws):
        shown = repr(ws)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        raise InvalidInput(
            f"malformed workspace id {shown}",
            hint="workspace ids look like 'ws-' followed by 16 characters a-z/2-7, as returned by create",
            details={"field": "workspace_id"},
        )
    return ws


def sha256_text(text: str) -> str:
    """Hex SHA-256 of the UTF-8 encoding of ``text``."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def unified_diff(old: str, new: str, fromfile: str, tofile: str, *, max_bytes: int = DEFAULT_MAX_DIFF_BYTES) -> str:
    """A git-style unified diff of two texts (``\\ No newline at end of file`` markers included).

    Diffs longer than ``max_bytes`` characters are cut with a trailing marker line.
    """
    out: list[str] = []
    total = 0
    for line in difflib.unified_diff(
        old.splitlines(keepends=True), new.splitlines(keepends=True), fromfile=fromfile, tofile=tofile, n=3
    ):
        if not line.endswith("\n"):
            line += "\n\\ No newline at end of file\n"
        total += len(line)
        if total > max_bytes:
            out.append(f"... diff truncated at {max_bytes} characters ...\n")
            break
        out.append(line)
    return "".join(out)


def _check_int(name: str, value: object, *, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum or (maximum is not None and value > maximum):
        rng = f">= {minimum}" if maximum is None else f"between {minimum} and {maximum}"
        raise InvalidInput(f"{name} must be an integer {rng}, got {value!r}", details={"field": name})
    return value


def _check_text(name: str, value: object, *, max_bytes: int, allow_empty: bool = True) -> str:
    if not isinstance(value, str):
        raise InvalidInput(f"{name} must be a string, got {type(value).__name__}", details={"field": name})
    try:
        size = len(value.encode("utf-8"))
    except UnicodeEncodeError:
        raise InvalidInput(f"{name} is not valid Unicode (lone surrogate)", details={"field": name}) from None
    if size > max_bytes:
        raise InvalidInput(
            f"{name} is too large: {size} bytes (limit {max_bytes})",
            hint="split or shorten it",
            details={"field": name, "size": size, "limit": max_bytes},
        )
    if "\x00" in value:
        raise InvalidInput(f"{name} contains a NUL character", details={"field": name})
    if not allow_empty and not value.strip():
        raise InvalidInput(f"{name} must not be empty", details={"field": name})
    return value
