"""Storyboards: captioned world frames composed into one PNG grid (the paper's execution figure).

numpy + zlib only (PNG codec in :mod:`tapas_mcp.world.png`, captions with the small built-in 5x7
bitmap font below) so the server process stays light: no imaging library, no matplotlib, no
pybullet. Captions are upper-cased ASCII; a caption containing "fail" or "critical" gets a red band.
Files live under ``<TAPAS_HOME>/storyboards/<workspace>/`` and are served as the MCP resource
``tapas://workspaces/{id}/storyboard.png``.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.workspaces.store import validate_workspace_id
from tapas_mcp.world.png import MAX_PIXELS, decode_png, encode_png

__all__ = ["compose_storyboard", "save_storyboard", "storyboard_path", "load_storyboard", "render_text",
           "remove_storyboards", "storyboards_root", "MAX_FRAMES"]

MAX_FRAMES = 64
MAX_FRAME_BYTES = 8 * 1024 * 1024
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,80}\.png$")

# 5x7 glyphs, rows top to bottom ('#' ink). Lower case is drawn as upper case.
_GLYPHS_SRC = {
    "A": ".###. #...# #...# ##### #...# #...# #...#", "B": "####. #...# #...# ####. #...# #...# ####.",
    "C": ".###. #...# #.... #.... #.... #...# .###.", "D": "####. #...# #...# #...# #...# #...# ####.",
    "E": "##### #.... #.... ####. #.... #.... #####", "F": "##### #.... #.... ####. #.... #.... #....",
    "G": ".###. #...# #.... #.### #...# #...# .####", "H": "#...# #...# #...# ##### #...# #...# #...#",
    "I": ".###. ..#.. ..#.. ..#.. ..#.. ..#.. .###.", "J": "..### ...#. ...#. ...#. ...#. #..#. .##..",
    "K": "#...# #..#. #.#.. ##... #.#.. #..#. #...#", "L": "#.... #.... #.... #.... #.... #.... #####",
    "M": "#...# ##.## #.#.# #.#.# #...# #...# #...#", "N": "#...# #...# ##..# #.#.# #..## #...# #...#",
    "O": ".###. #...# #...# #...# #...# #...# .###.", "P": "####. #...# #...# ####. #.... #.... #....",
    "Q": ".###. #...# #...# #...# #.#.# #..#. .##.#", "R": "####. #...# #...# ####. #.#.. #..#. #...#",
    "S": ".#### #.... #.... .###. ....# ....# ####.", "T": "##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#..",
    "U": "#...# #...# #...# #...# #...# #...# .###.", "V": "#...# #...# #...# #...# #...# .#.#. ..#..",
    "W": "#...# #...# #...# #.#.# #.#.# #.#.# .#.#.", "X": "#...# #...# .#.#. ..#.. .#.#. #...# #...#",
    "Y": "#...# #...# .#.#. ..#.. ..#.. ..#.. ..#..", "Z": "##### ....# ...#. ..#.. .#... #.... #####",
    "0": ".###. #...# #..## #.#.# ##..# #...# .###.", "1": "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.",
    "2": ".###. #...# ....# ...#. ..#.. .#... #####", "3": "##### ...#. ..#.. ...#. ....# #...# .###.",
    "4": "...#. ..##. .#.#. #..#. ##### ...#. ...#.", "5": "##### #.... ####. ....# ....# #...# .###.",
    "6": "..##. .#... #.... ####. #...# #...# .###.", "7": "##### ....# ...#. ..#.. .#... .#... .#...",
    "8": ".###. #...# #...# .###. #...# #...# .###.", "9": ".###. #...# #...# .#### ....# ...#. .##..",
    " ": "..... ..... ..... ..... ..... ..... .....", ".": "..... ..... ..... ..... ..... .##.. .##..",
    ",": "..... ..... ..... ..... .##.. ..#.. .#...", ":": "..... .##.. .##.. ..... .##.. .##.. .....",
    ";": "..... .##.. .##.. ..... .##.. ..#.. .#...", "(": "...#. ..#.. .#... .#... .#... ..#.. ...#.",
    ")": ".#... ..#.. ...#. ...#. ...#. ..#.. .#...", "-": "..... ..... ..... ##### ..... ..... .....",
    "_": "..... ..... ..... ..... ..... ..... #####", "/": "..... ....# ...#. ..#.. .#... #.... .....",
    "'": "..#.. ..#.. .#... ..... ..... ..... .....", '"': ".#.#. .#.#. ..... ..... ..... ..... .....",
    "!": "..#.. ..#.. ..#.. ..#.. ..#.. ..... ..#..", "?": ".###. #...# ....# ...#. ..#.. ..... ..#..",
    "+": "..... ..#.. ..#.. ##### ..#.. ..#.. .....", "=": "..... ..... ##### ..... ##### ..... .....",
    ">": ".#... ..#.. ...#. ....# ...#. ..#.. .#...", "<": "...#. ..#.. .#... #.... .#... ..#.. ...#.",
    "#": ".#.#. .#.#. ##### .#.#. ##### .#.#. .#.#.", "%": "##... ##..# ...#. ..#.. .#... #..## ...##",
    "*": "..... ..#.. #.#.# .###. #.#.# ..#.. .....", "[": ".###. .#... .#... .#... .#... .#... .###.",
    "]": ".###. ...#. ...#. ...#. ...#. ...#. .###.", "&": ".##.. #..#. #.#.. .#... #.#.# #..#. .##.#",
    "@": ".###. #...# #.### #.#.# #.### #.... .###.",
}
_GLYPHS = {ch: np.array([[c == "#" for c in row] for row in rows.split()], dtype=bool)
           for ch, rows in _GLYPHS_SRC.items()}
_GW, _GH = 5, 7

_BG = np.array([236, 236, 236], dtype=np.uint8)
_BAND = np.array([255, 255, 255], dtype=np.uint8)
_BAND_FAIL = np.array([255, 222, 222], dtype=np.uint8)
_INK = np.array([30, 30, 30], dtype=np.uint8)
_FRAME_EDGE = np.array([120, 120, 120], dtype=np.uint8)


def _glyph(ch: str) -> np.ndarray:
    return _GLYPHS.get(ch.upper(), _GLYPHS["?"])


def _wrap(text: str, width: int, max_lines: int) -> list[str]:
    """Word-wrap to ``width`` characters; long words are broken; the last line ends with '...' if cut."""
    words = " ".join(str(text).split()).split(" ") if str(text).strip() else []
    lines: list[str] = []
    cur = ""
    for w in words:
        while len(w) > width:
            if cur:
                lines.append(cur)
                cur = ""
            lines.append(w[:width])
            w = w[width:]
        if not cur:
            cur = w
        elif len(cur) + 1 + len(w) <= width:
            cur += " " + w
        else:
            lines.append(cur)
            cur = w
    if cur:
        lines.append(cur)
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        last = lines[-1][: max(0, width - 3)]
        lines[-1] = last + "..."
    return lines


def render_text(img: np.ndarray, x: int, y: int, text: str, *, scale: int = 2,
                color: np.ndarray = _INK) -> None:
    """Draw ``text`` (one line) into ``img`` at (x, y) with the 5x7 font, clipped to the image."""
    h, w, _ = img.shape
    for i, ch in enumerate(text):
        gx = x + i * (_GW + 1) * scale
        if gx >= w:
            break
        mask = np.kron(_glyph(ch), np.ones((scale, scale), dtype=bool))
        mh = min(mask.shape[0], h - y)
        mw = min(mask.shape[1], w - gx)
        if mh <= 0 or mw <= 0:
            continue
        region = img[y:y + mh, gx:gx + mw]
        region[mask[:mh, :mw]] = color


def _is_failure(caption: str) -> bool:
    """Red band: a failed step, or an execution that ended critical (e.g. no skill ran)."""
    low = caption.lower()
    return "fail" in low or "critical" in low


def compose_storyboard(frames: list[tuple[str, bytes]], *, columns: int = 4, title: str | None = None) -> bytes:
    """Compose ``(caption, png)`` frames into one PNG grid, captions in a band under each frame.

    Frames of different sizes are centred in equal cells. At most :data:`MAX_FRAMES` frames.
    """
    if not isinstance(frames, list) or not frames:
        raise InvalidInput("a storyboard needs at least one (caption, png) frame")
    if len(frames) > MAX_FRAMES:
        raise InvalidInput(f"{len(frames)} frames; a storyboard holds at most {MAX_FRAMES}",
                           hint="keep the key steps (first, failures, re-plans, last)")
    if not isinstance(columns, int) or not 1 <= columns <= 12:
        raise InvalidInput(f"columns must be an integer in 1..12, got {columns!r}")
    images: list[tuple[str, np.ndarray]] = []
    for i, item in enumerate(frames):
        if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[1], (bytes, bytearray))):
            raise InvalidInput(f"frame {i} must be a (caption, png bytes) pair")
        caption, png = item
        if len(png) > MAX_FRAME_BYTES:
            raise InvalidInput(f"frame {i} is {len(png)} bytes; at most {MAX_FRAME_BYTES}")
        try:
            images.append((str(caption or ""), decode_png(bytes(png))))
        except InvalidInput as exc:
            raise InvalidInput(f"frame {i}: {exc.message}", hint=exc.hint) from None
    cell_w = max(im.shape[1] for _, im in images)
    cell_h = max(im.shape[0] for _, im in images)
    scale = 2 if cell_w >= 160 else 1
    adv, line_h, pad, margin = (_GW + 1) * scale, (_GH + 2) * scale, 4 * scale, 8
    chars = max(4, (cell_w - 2 * pad) // adv)
    wrapped = [_wrap(c, chars, 3) for c, _ in images]
    band_h = 2 * pad + line_h * max(1, max(len(w) for w in wrapped))
    cols = min(columns, len(images))
    rows = -(-len(images) // cols)
    title_lines = _wrap(title, max(4, (cols * (cell_w + margin) - 2 * pad) // adv), 2) if title else []
    title_h = (2 * pad + line_h * len(title_lines)) if title_lines else 0
    out_w = margin + cols * (cell_w + margin)
    out_h = title_h + margin + rows * (cell_h + band_h + margin)
    if out_w * out_h > MAX_PIXELS:
        raise InvalidInput(f"the storyboard would be {out_w}x{out_h} pixels; at most {MAX_PIXELS}",
                           hint="use smaller frames or fewer of them")
    canvas = np.empty((out_h, out_w, 3), dtype=np.uint8)
    canvas[:] = _BG
    for li, line in enumerate(title_lines):
        render_text(canvas, margin + pad, pad + li * line_h, line, scale=scale)
    for k, ((caption, im), lines) in enumerate(zip(images, wrapped)):
        r, c = divmod(k, cols)
        x0 = margin + c * (cell_w + margin)
        y0 = title_h + margin + r * (cell_h + band_h + margin)
        canvas[y0:y0 + cell_h, x0:x0 + cell_w] = _FRAME_EDGE
        ih, iw, _ = im.shape
        oy, ox = y0 + (cell_h - ih) // 2, x0 + (cell_w - iw) // 2
        canvas[oy:oy + ih, ox:ox + iw] = im
        by = y0 + cell_h
        canvas[by:by + band_h, x0:x0 + cell_w] = _BAND_FAIL if _is_failure(caption) else _BAND
        for li, line in enumerate(lines):
            render_text(canvas[:, :x0 + cell_w], x0 + pad, by + pad + li * line_h, line, scale=scale)
    return encode_png(canvas)


def storyboards_root(home: str | os.PathLike[str]) -> Path:
    """The folder holding one storyboard folder per workspace."""
    return Path(home) / "storyboards"


def _folder(rt: Runtime, workspace: str) -> Path:
    rt.store.get(workspace)  # validates the id and that the workspace exists
    return storyboards_root(rt.settings.home) / workspace


def remove_storyboards(home: str | os.PathLike[str], workspace: str) -> int:
    """Remove ``<home>/storyboards/<workspace>`` (a workspace that was deleted); returns the number
    of files removed. Links are removed, never followed; a missing folder is 0."""
    folder = storyboards_root(home) / validate_workspace_id(workspace)
    if folder.is_symlink():
        folder.unlink()
        return 1
    if not folder.is_dir():
        return 0
    count = sum(1 for p in folder.rglob("*") if p.is_symlink() or not p.is_dir())
    shutil.rmtree(folder)  # does not follow links inside the tree
    return count


def storyboard_path(rt: Runtime, workspace: str, name: str = "storyboard.png") -> Path:
    """Where :func:`save_storyboard` puts ``name`` for ``workspace`` (the file may not exist yet)."""
    if not isinstance(name, str) or not _NAME_RE.match(name) or ".." in name:
        raise InvalidInput(f"invalid storyboard name {str(name)[:60]!r}",
                           hint="letters, digits, '_', '-', '.', ending in .png, no path")
    return _folder(rt, workspace) / name


def save_storyboard(rt: Runtime, workspace: str, png: bytes, name: str = "storyboard.png") -> Path:
    """Write ``png`` atomically under ``<home>/storyboards/<workspace>/<name>``; returns the path."""
    if not isinstance(png, (bytes, bytearray)) or not bytes(png[:8]) == b"\x89PNG\r\n\x1a\n":
        raise InvalidInput("save_storyboard needs PNG bytes")
    path = storyboard_path(rt, workspace, name)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(png)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def load_storyboard(rt: Runtime, workspace: str, name: str = "storyboard.png") -> bytes:
    """The saved storyboard's bytes (NotFound when none was saved, or when the workspace is not the
    caller's: the files are keyed by workspace id only, so the store's owner check comes first)."""
    rt.store.get(workspace)
    path = storyboard_path(rt, workspace, name)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise NotFound(f"workspace {workspace} has no storyboard yet",
                       hint="execute_plan saves one (storyboard=true)") from None
