"""Storyboards: PNG codec without pybullet, grid composition, captions, saving, the MCP resource."""

from __future__ import annotations

import struct
import subprocess
import sys
import types
import zlib

import numpy as np
import pytest
from mcp import Client

from tapas_mcp.config import load_settings
from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.ops.storyboard import compose_storyboard, load_storyboard, save_storyboard, storyboard_path
from tapas_mcp.workspaces import WorkspaceStore
from tapas_mcp.world.png import decode_png, encode_png, png_size


def _frame(h: int, w: int, colour: tuple[int, int, int]) -> np.ndarray:
    im = np.zeros((h, w, 3), dtype=np.uint8)
    im[:] = colour
    im[h // 4: h // 2, w // 4: w // 2] = 255 - np.array(colour, dtype=np.uint8)
    return im


def _png(rows: np.ndarray, ctype: int, ftype: int) -> bytes:
    """A PNG written with one scanline filter for every row (to test the decoder's unfiltering)."""
    h, w, c = rows.shape
    bpp = c
    out = bytearray()
    prev = np.zeros(w * c, dtype=np.int32)
    for y in range(h):
        line = rows[y].reshape(-1).astype(np.int32)
        enc = np.zeros_like(line)
        for i in range(len(line)):
            left = line[i - bpp] if i >= bpp else 0
            up = prev[i]
            ul = prev[i - bpp] if i >= bpp else 0
            if ftype == 0:
                pred = 0
            elif ftype == 1:
                pred = left
            elif ftype == 2:
                pred = up
            elif ftype == 3:
                pred = (left + up) >> 1
            else:
                p = left + up - ul
                pa, pb, pc = abs(p - left), abs(p - up), abs(p - ul)
                pred = left if pa <= pb and pa <= pc else (up if pb <= pc else ul)
            enc[i] = (line[i] - pred) & 0xFF
        out += bytes([ftype]) + enc.astype(np.uint8).tobytes()
        prev = line

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, ctype, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(out))) + chunk(b"IEND", b""))


def test_png_module_does_not_load_pybullet():
    code = ("import sys; import tapas_mcp.world.png, tapas_mcp.ops.storyboard, tapas_mcp.ops.replan; "
            "print('pybullet' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("ftype", [0, 1, 2, 3, 4])
def test_decoder_undoes_every_filter_and_composites_alpha(ftype):
    rng = np.random.default_rng(ftype)
    rgb = rng.integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    assert (decode_png(_png(rgb, 2, ftype)) == rgb).all()
    rgba = np.concatenate([rgb, np.full((5, 7, 1), 255, np.uint8)], axis=2)
    rgba[0, 0, 3] = 0  # transparent -> white
    dec = decode_png(_png(rgba, 6, ftype))
    assert (dec[0, 0] == 255).all() and (dec[1:] == rgb[1:]).all()
    grey = rng.integers(0, 256, size=(3, 4, 1), dtype=np.uint8)
    assert (decode_png(_png(grey, 0, ftype)) == np.repeat(grey, 3, axis=2)).all()


def test_encoder_roundtrip_and_bad_pngs():
    im = _frame(9, 13, (10, 200, 30))
    png = encode_png(im)
    assert png_size(png) == (13, 9) and (decode_png(png) == im).all()
    with pytest.raises(InvalidInput, match="signature"):
        decode_png(b"GIF89a....")
    with pytest.raises(InvalidInput, match="CRC"):
        decode_png(png[:30] + bytes([png[30] ^ 0xFF]) + png[31:])
    with pytest.raises(InvalidInput, match="truncated"):
        decode_png(png[:-20])
    with pytest.raises(InvalidInput, match="palette|unsupported"):
        decode_png(_png(np.zeros((2, 2, 1), np.uint8), 3, 0))


def test_grid_layout_frames_and_captions():
    colours = [(200, 0, 0), (0, 160, 0), (0, 0, 200), (200, 200, 0), (0, 200, 200)]
    frames = [(f"{i + 1}. step {i + 1} ok", encode_png(_frame(60, 80, c))) for i, c in enumerate(colours)]
    frames[3] = ("4. pick(red) FAILED: grasp_failed", frames[3][1])
    png = compose_storyboard(frames, columns=2)
    w, h = png_size(png)
    img = decode_png(png)
    assert img.shape == (h, w, 3)
    # 2 columns x 3 rows of 80 px wide cells with 8 px margins; frames < 160 px use the 1x font
    assert w == 8 + 2 * (80 + 8)
    cells = []
    for k in range(len(frames)):  # every frame is pasted unchanged at its grid position
        r, c = divmod(k, 2)
        x0 = 8 + c * 88
        band = (h - 8 - 3 * (60 + 8)) // 3
        y0 = 8 + r * (60 + band + 8)
        assert (img[y0:y0 + 60, x0:x0 + 80] == _frame(60, 80, colours[k])).all(), k
        cells.append(img[y0 + 60:y0 + 60 + band, x0:x0 + 80])
    for k, cell in enumerate(cells):  # a caption was drawn (dark ink) in every band
        assert (cell.sum(axis=2) < 200).sum() > 20, k
    assert (cells[3][1, 40] == [255, 222, 222]).all() and (cells[0][1, 40] == 255).all()  # failure band is red
    # the 6th grid cell is empty background
    assert (img[8 + 2 * (60 + band + 8):, 8 + 88:] == 236).all()


def test_mixed_sizes_title_and_limits():
    frames = [("a", encode_png(_frame(240, 320, (50, 50, 50)))), ("b", encode_png(_frame(100, 200, (9, 9, 9))))]
    png = compose_storyboard(frames, columns=4, title="colour tower: 2 steps")
    w, h = png_size(png)
    assert w == 8 + 2 * (320 + 8) and h > 240 + 8
    with pytest.raises(InvalidInput):
        compose_storyboard([])
    with pytest.raises(InvalidInput, match="at most"):
        compose_storyboard([("x", frames[1][1])] * 65)
    with pytest.raises(InvalidInput, match="frame 1"):
        compose_storyboard([frames[0], ("bad", b"not a png")])
    with pytest.raises(InvalidInput, match="columns"):
        compose_storyboard(frames, columns=0)


def _light_rt(settings):
    return types.SimpleNamespace(settings=settings, store=WorkspaceStore(settings.db_path))


def test_save_load_and_names(tmp_path):
    settings = load_settings(env={}, home=str(tmp_path / "home"))
    settings.home.mkdir(parents=True)
    rt = _light_rt(settings)
    ws = rt.store.create("sb").id
    png = compose_storyboard([("1. pick(red) ok", encode_png(_frame(20, 30, (1, 2, 3))))])
    path = save_storyboard(rt, ws, png)
    assert path == settings.home / "storyboards" / ws / "storyboard.png" and path.read_bytes() == png
    assert load_storyboard(rt, ws) == png
    assert [p.name for p in path.parent.iterdir()] == ["storyboard.png"]  # no temp file left
    for bad in ("../x.png", "a/b.png", "x.jpg", ".hidden.png", ""):
        with pytest.raises(InvalidInput):
            storyboard_path(rt, ws, bad)
    with pytest.raises(InvalidInput):
        save_storyboard(rt, ws, b"no png")
    with pytest.raises(NotFound):
        load_storyboard(rt, ws, "other.png")
    with pytest.raises(NotFound):
        save_storyboard(rt, "ws-aaaaaaaaaaaaaaaa", png)
    rt.store.close()


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.mark.anyio
async def test_storyboard_resource_over_mcp(tmp_path):
    from tapas_mcp.server import build_server

    settings = load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1)
    settings.home.mkdir(parents=True)
    rt = _light_rt(settings)
    ws = rt.store.create("sb").id
    png = compose_storyboard([("1. pick(red) ok", encode_png(_frame(20, 30, (1, 2, 3))))])
    async with Client(build_server(settings)) as client:
        templates = (await client.list_resource_templates()).resource_templates
        assert any(t.uri_template.endswith("/storyboard.png") and t.mime_type == "image/png" for t in templates)
        with pytest.raises(Exception, match="no storyboard"):
            await client.read_resource(f"tapas://workspaces/{ws}/storyboard.png")
        save_storyboard(rt, ws, png)
        res = await client.read_resource(f"tapas://workspaces/{ws}/storyboard.png")
    import base64

    assert base64.b64decode(res.contents[0].blob) == png and res.contents[0].mime_type == "image/png"
    rt.store.close()
