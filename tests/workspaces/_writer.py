"""Helper process for the multi-process and kill -9 tests (not a test module).

usage: python _writer.py DB WS OUT N [SIZE]

Commits N versions of the workspace's "domain" (N <= 0: forever) and, after each commit,
appends "committed <version> <sha256>\\n" to OUT, flushed and fsynced.  Prints "ready" on
stdout once the store is open.  Each text is unique
(pid + counter + random) and about SIZE bytes, so commits are never "unchanged".
"""

from __future__ import annotations

import os
import secrets
import sys


def main() -> None:
    db, ws, out, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    size = int(sys.argv[5]) if len(sys.argv) > 5 else 2000
    from tapas_mcp.workspaces import WorkspaceStore

    store = WorkspaceStore(db)
    fd = os.open(out, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    i = 0
    while n <= 0 or i < n:
        i += 1
        head = f"# writer {os.getpid()} commit {i} {secrets.token_hex(8)}\n"
        body = ("(:action move :parameters (?x) :effect (at ?x))\n" * (size // 48 + 1))[:size]
        v = store.commit(ws, "domain", head + body, author="writer", reason=f"loop {i}")
        os.write(fd, f"committed {v.version} {v.sha256}\n".encode())
        os.fsync(fd)
    os.close(fd)
    store.close()


if __name__ == "__main__":
    main()
