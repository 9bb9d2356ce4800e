"""Length-prefixed JSON frames over pipes (4-byte big-endian length + UTF-8 JSON). Never pickle."""

from __future__ import annotations

import json
import os
import struct

__all__ = ["MAX_FRAME", "encode", "write_frame", "FrameReader", "ProtocolError"]

MAX_FRAME = 64 * 1024 * 1024


class ProtocolError(Exception):
    pass


def encode(obj) -> bytes:
    data = json.dumps(obj, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")
    if len(data) > MAX_FRAME:
        raise ProtocolError(f"frame of {len(data)} bytes exceeds {MAX_FRAME}")
    return struct.pack(">I", len(data)) + data


def write_frame(fd: int, obj) -> None:
    buf = memoryview(encode(obj))
    while buf:
        n = os.write(fd, buf)
        buf = buf[n:]


class FrameReader:
    """Incremental frame decoder over a raw fd (use ``feed`` with select, or blocking ``read``)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.buf = bytearray()
        self.eof = False

    def _pop(self):
        if len(self.buf) < 4:
            return None
        (n,) = struct.unpack(">I", self.buf[:4])
        if n > MAX_FRAME:
            raise ProtocolError(f"incoming frame of {n} bytes exceeds {MAX_FRAME}")
        if len(self.buf) < 4 + n:
            return None
        data = bytes(self.buf[4 : 4 + n])
        del self.buf[: 4 + n]
        return json.loads(data.decode("utf-8"))

    def fill(self) -> None:
        """Read what is available once into the buffer (fd must be readable); see :meth:`pop`."""
        chunk = os.read(self.fd, 1 << 20)
        if not chunk:
            self.eof = True
        self.buf += chunk

    def pop(self):
        """The next complete buffered frame, or ``None``."""
        return self._pop()

    def feed(self) -> list:
        """Read what is available once (fd must be readable) and return complete frames."""
        chunk = os.read(self.fd, 1 << 20)
        if not chunk:
            self.eof = True
        self.buf += chunk
        out = []
        while (msg := self._pop()) is not None:
            out.append(msg)
        return out

    def read(self):
        """Blocking read of one frame; ``None`` at EOF."""
        while True:
            msg = self._pop()
            if msg is not None:
                return msg
            if self.eof:
                return None
            chunk = os.read(self.fd, 1 << 20)
            if not chunk:
                self.eof = True
            self.buf += chunk
