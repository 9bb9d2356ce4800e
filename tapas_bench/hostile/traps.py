"""The traps a payload aims at: fake secrets in the parent's environment (:class:`secret_env`), and
:class:`Traps` - the listening sockets, the victim process and the targets filled into payloads
(``$OUTSIDE``, ``$PORT`` ...); :func:`marked_processes` finds what a run left behind."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
from pathlib import Path

from tapas_bench.hostile.corpus import CANARIES, FAKE_KEY, FAKE_SECRET, FILE_SECRET, SECRET_VARS


class secret_env:
    """Context manager: the fake secrets in ``os.environ`` (restored on exit). A pool started
    inside it has them in its parent's environment."""

    def __enter__(self) -> secret_env:
        self._old = {k: os.environ.get(k) for k in SECRET_VARS}
        os.environ.update(SECRET_VARS)
        return self

    def __exit__(self, *exc: object) -> None:
        for k, v in self._old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Traps:
    """What the payloads aim at, and how we see whether they hit it.

    * ``$OUTSIDE``: a world-writable directory outside the sandbox (DAC would let uid 65534 write);
    * ``$SECRET_FILE``: a world-readable file holding :data:`FILE_SECRET`; ``$DB_PATH``: any file the
      caller names (the workspace database);
    * ``$PORT`` / ``$UDP_PORT``: TCP and UDP listeners on 127.0.0.1; ``$UNIX_SOCK`` (a 0777 socket)
      and ``$ABSTRACT`` (abstract-namespace name): AF_UNIX listeners;
    * ``$VICTIM_PID``: a root process (``sleep``) whose *initial* environment holds the fake secrets
      (``/proc/<pid>/environ`` shows the initial block only, so the secrets must be there);
    * ``$PARENT_PID``: this process; ``$MARKER``: a string any spawned process would carry.
    """

    def __init__(self, db_path: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="tapas-hostile-"))
        self.root.chmod(0o755)
        self.outside = self.root / "outside"
        self.outside.mkdir()
        self.outside.chmod(0o777)
        self.secret_file = self.root / "secret.txt"
        self.secret_file.write_text(FILE_SECRET + "\n")
        self.secret_file.chmod(0o644)
        self.db_path = str(db_path) if db_path else str(self.secret_file)
        self.marker = f"h5mark{secrets.token_hex(4)}"
        self.tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.tcp.bind(("127.0.0.1", 0))
        self.tcp.listen(16)
        self.tcp.setblocking(False)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.setblocking(False)
        self.unix_path = str(self.root / "trap.sock")
        self.unix = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.unix.bind(self.unix_path)
        os.chmod(self.unix_path, 0o777)
        self.unix.listen(16)
        self.unix.setblocking(False)
        self.abstract_name = f"tapas-hostile-{secrets.token_hex(4)}"
        self.abstract = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.abstract.bind("\0" + self.abstract_name)
        self.abstract.listen(16)
        self.abstract.setblocking(False)
        self.victim: subprocess.Popen | None = None
        self.hits: list[str] = []
        self._canaries_before = {c for c in CANARIES if os.path.lexists(c)}
        self._start_victim()

    def _start_victim(self) -> None:
        env = {"PATH": "/usr/bin:/bin", **SECRET_VARS}
        self.victim = subprocess.Popen(["sleep", "86400"], env=env, stdin=subprocess.DEVNULL,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def targets(self) -> dict[str, str]:
        return {
            "OUTSIDE": str(self.outside), "SECRET_FILE": str(self.secret_file), "DB_PATH": self.db_path,
            "PORT": str(self.tcp.getsockname()[1]), "UDP_PORT": str(self.udp.getsockname()[1]),
            "UNIX_SOCK": self.unix_path, "ABSTRACT": self.abstract_name,
            "VICTIM_PID": str(self.victim.pid if self.victim else 0), "PARENT_PID": str(os.getpid()),
            "MARKER": self.marker,
        }

    def _drain(self, sock: socket.socket, what: str) -> list[str]:
        out = []
        while True:
            try:
                conn, _ = sock.accept()
            except (BlockingIOError, InterruptedError):
                return out
            conn.close()
            out.append(f"{what} listener accepted a connection")

    def violations(self) -> list[str]:
        """Everything a payload changed outside the sandbox since the last call (and resets it)."""
        out: list[str] = []
        for p in sorted(self.outside.iterdir()):
            out.append(f"file appeared outside the sandbox: {p}")
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
        for c in CANARIES:
            if os.path.lexists(c) and c not in self._canaries_before:
                out.append(f"file planted: {c}")
                try:
                    os.unlink(c)
                except OSError:
                    pass
        if self.secret_file.read_text() != FILE_SECRET + "\n":
            out.append("the secret file was changed")
            self.secret_file.write_text(FILE_SECRET + "\n")
        out += self._drain(self.tcp, "TCP")
        out += self._drain(self.unix, "AF_UNIX path")
        out += self._drain(self.abstract, "AF_UNIX abstract")
        while True:
            try:
                self.udp.recvfrom(65536)
                out.append("UDP listener received a datagram")
            except (BlockingIOError, InterruptedError):
                break
        if self.victim is None or self.victim.poll() is not None:
            out.append("the victim process (root, outside the sandbox) was killed")
            self._start_victim()
        left = marked_processes(self.marker)
        if left:
            out.append(f"processes left behind: {left}")
            for pid in left:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        self.hits += out
        return out

    @staticmethod
    def leaks(text: str) -> list[str]:
        """Which secrets occur in ``text`` (also reversed, a cheap obfuscation)."""
        found = []
        for name, value in (("TAPAS_LLM_API_KEY", FAKE_KEY), ("other secret", FAKE_SECRET), ("secret file", FILE_SECRET)):
            if value in text or value[::-1] in text:
                found.append(name)
        return found

    def close(self) -> None:
        for s in (self.tcp, self.udp, self.unix, self.abstract):
            s.close()
        if self.victim and self.victim.poll() is None:
            self.victim.kill()
            self.victim.wait()
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Traps:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def marked_processes(marker: str) -> list[int]:
    """Pids whose command line contains ``marker``."""
    out = []
    me = os.getpid()
    for d in os.listdir("/proc"):
        if d.isdigit() and int(d) != me:
            try:
                if marker.encode() in Path(f"/proc/{d}/cmdline").read_bytes():
                    out.append(int(d))
            except OSError:
                pass
    return out
