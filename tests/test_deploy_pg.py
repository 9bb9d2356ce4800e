"""deploy/pg.sh: starts a throw-away PostgreSQL that a client reaches with the URL it prints (as an
unprivileged user, loopback only, its files in one temp dir) and `stop` removes every trace."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "deploy" / "pg.sh"


def _have_postgres() -> bool:
    return any(Path("/usr/lib/postgresql").glob("*/bin/initdb")) or shutil.which("initdb") is not None


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


@pytest.mark.skipif(os.geteuid() != 0 and not _have_postgres() and not os.environ.get("CI"),
                    reason="needs PostgreSQL's binaries, or root to install them")
def test_start_prints_a_working_url_and_stop_removes_everything():
    psycopg = pytest.importorskip("psycopg")
    started = _run("start")
    assert started.returncode == 0, started.stderr
    lines = dict(line.split("=", 1) for line in started.stdout.splitlines())
    assert set(lines) == {"TAPAS_TEST_PG_URL", "TAPAS_PG_DIR"}
    url, folder = lines["TAPAS_TEST_PG_URL"], Path(lines["TAPAS_PG_DIR"])
    try:
        assert url.startswith("postgresql://tapas:") and "@127.0.0.1:" in url
        pid = int((folder / "data" / "postmaster.pid").read_text().split()[0])
        assert any(p.name.startswith(".s.PGSQL.") for p in (folder / "sock").iterdir())  # its socket is in the dir
        assert os.stat(folder / "data").st_uid != 0  # postgres never runs as root
        with psycopg.connect(url, connect_timeout=10) as conn:
            assert conn.execute("SELECT current_user, current_database()").fetchone() == ("tapas", "tapas")
            assert conn.execute("SHOW listen_addresses").fetchone()[0] == "127.0.0.1"
    finally:
        stopped = _run("stop", str(folder))
    assert stopped.returncode == 0, stopped.stderr
    assert not folder.exists()
    for _ in range(50):
        if not Path(f"/proc/{pid}").exists():
            break
        time.sleep(0.1)
    assert not Path(f"/proc/{pid}").exists()


def test_stop_refuses_a_folder_it_did_not_make(tmp_path):
    out = _run("stop", str(tmp_path))
    assert out.returncode == 1 and "not a directory made by deploy/pg.sh start" in out.stderr
    assert tmp_path.exists()
    assert _run("bogus").returncode == 2
