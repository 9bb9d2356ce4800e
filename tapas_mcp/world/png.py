"""PNG encode / decode with numpy and zlib only (no pybullet, no imaging library).

Lives apart from :mod:`tapas_mcp.world.base` because that module imports pybullet, which the
server process must never load; the server composes storyboards from the worlds' PNG frames.
The decoder covers what the worlds and common tools write: 8-bit greyscale, grey+alpha, RGB and
RGBA, non-interlaced, all five scanline filters. Anything else is a clear :class:`InvalidInput`.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from tapas_mcp.errors import InvalidInput

__all__ = ["encode_png", "decode_png", "png_size", "PNG_SIGNATURE", "MAX_PIXELS"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: refuse images above this many pixels (a decompression bomb would otherwise fill memory)
MAX_PIXELS = 16_000_000
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def encode_png(rgb: np.ndarray) -> bytes:
    """Encode an ``(h, w, 3)`` uint8 array as PNG (filter 0 scanlines, zlib level 6)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InvalidInput(f"encode_png needs an (h, w, 3) array, got shape {tuple(rgb.shape)}")
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = np.zeros((h, w * 3 + 1), dtype=np.uint8)
    raw[:, 1:] = rgb.reshape(h, w * 3)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)) + chunk(b"IEND", b""))


def _chunks(data: bytes):
    if not isinstance(data, (bytes, bytearray)) or not data.startswith(PNG_SIGNATURE):
        raise InvalidInput("not a PNG image (missing PNG signature)")
    pos = len(PNG_SIGNATURE)
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        tag = bytes(data[pos + 4:pos + 8])
        body = bytes(data[pos + 8:pos + 8 + length])
        if len(body) != length or pos + 12 + length > len(data):
            raise InvalidInput(f"truncated PNG: chunk {tag!r} is cut off")
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        if zlib.crc32(tag + body) & 0xFFFFFFFF != crc:
            raise InvalidInput(f"corrupt PNG: bad CRC in chunk {tag!r}")
        yield tag, body
        if tag == b"IEND":
            return
        pos += 12 + length
    raise InvalidInput("truncated PNG: no IEND chunk")


def png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` from the IHDR chunk (header only, nothing decompressed)."""
    if not isinstance(data, (bytes, bytearray)) or len(data) < 24 or not data.startswith(PNG_SIGNATURE) \
            or data[12:16] != b"IHDR":
        raise InvalidInput("not a PNG image (no IHDR header)")
    return struct.unpack(">II", data[16:24])


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def _unfilter(raw: np.ndarray, h: int, stride: int, bpp: int) -> np.ndarray:
    out = np.zeros((h, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(h):
        ftype = int(raw[y, 0])
        line = raw[y, 1:].copy()
        if ftype == 0:
            pass
        elif ftype == 1:  # Sub: running sum per channel, modulo 256
            line = (np.cumsum(line.reshape(-1, bpp).astype(np.uint32), axis=0) & 0xFF).astype(np.uint8).reshape(-1)
        elif ftype == 2:  # Up
            line = line + prev
        elif ftype in (3, 4):  # Average / Paeth depend on the reconstructed left byte: sequential
            vals = line.astype(np.int32).tolist()
            up = prev.astype(np.int32).tolist()
            for i in range(stride):
                left = vals[i - bpp] if i >= bpp else 0
                if ftype == 3:
                    vals[i] = (vals[i] + ((left + up[i]) >> 1)) & 0xFF
                else:
                    ul = up[i - bpp] if i >= bpp else 0
                    vals[i] = (vals[i] + _paeth(left, up[i], ul)) & 0xFF
            line = np.array(vals, dtype=np.uint8)
        else:
            raise InvalidInput(f"corrupt PNG: unknown scanline filter {ftype} in row {y}")
        out[y] = line
        prev = line
    return out


def decode_png(data: bytes) -> np.ndarray:
    """Decode a PNG into an ``(h, w, 3)`` uint8 RGB array (alpha composited on white)."""
    header = None
    idat: list[bytes] = []
    for tag, body in _chunks(data):
        if tag == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif tag == b"IDAT":
            idat.append(body)
        elif tag == b"PLTE":
            raise InvalidInput("palette PNGs are not supported; send an RGB or RGBA PNG")
    if header is None:
        raise InvalidInput("corrupt PNG: no IHDR chunk")
    w, h, depth, ctype, _comp, _filt, interlace = header
    if depth != 8 or ctype not in _CHANNELS or interlace != 0:
        raise InvalidInput(f"unsupported PNG (bit depth {depth}, colour type {ctype}, interlace {interlace}); "
                           "send an 8-bit non-interlaced grey, RGB or RGBA PNG")
    if w == 0 or h == 0 or w * h > MAX_PIXELS:
        raise InvalidInput(f"PNG of {w}x{h} pixels is outside 1..{MAX_PIXELS} pixels")
    bpp = _CHANNELS[ctype]
    stride = w * bpp
    expected = h * (stride + 1)
    dec = zlib.decompressobj()
    try:
        raw = dec.decompress(b"".join(idat), expected + 1)
    except zlib.error as exc:
        raise InvalidInput(f"corrupt PNG: image data does not decompress ({exc})") from None
    if len(raw) != expected:
        raise InvalidInput(f"corrupt PNG: {len(raw)} bytes of image data, expected {expected}")
    pix = _unfilter(np.frombuffer(raw, dtype=np.uint8).reshape(h, stride + 1), h, stride, bpp).reshape(h, w, bpp)
    if ctype == 0:
        return np.repeat(pix, 3, axis=2)
    if ctype == 2:
        return pix
    colour = np.repeat(pix[:, :, :1], 3, axis=2) if ctype == 4 else pix[:, :, :3]
    alpha = pix[:, :, -1:].astype(np.uint16)
    return ((colour.astype(np.uint16) * alpha + 255 * (255 - alpha)) // 255).astype(np.uint8)
