"""Server mode: MemoryStore over chromadb.HttpClient against a real `chroma run` on 127.0.0.1."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.memory.store import MemoryStore


def _chroma_cli() -> str | None:
    exe = Path(sys.executable).with_name("chroma")
    return str(exe) if exe.exists() else shutil.which("chroma")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def chroma_server(tmp_path_factory):
    cli = _chroma_cli()
    if cli is None:
        pytest.skip("the `chroma` CLI (from the chromadb package) is not installed")
    port = _free_port()
    data = tmp_path_factory.mktemp("chroma-server")
    log = open(data / "server.log", "wb")
    proc = subprocess.Popen([cli, "run", "--path", str(data / "db"), "--host", "127.0.0.1", "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            if httpx.get(f"{url}/api/v2/heartbeat", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            log.close()
            pytest.skip(f"`chroma run` did not start offline: {(data / 'server.log').read_text(errors='replace')[-500:]}")
        time.sleep(0.2)
    yield url
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def test_http_mode_via_env(chroma_server, monkeypatch, tapas_home):
    monkeypatch.setenv("TAPAS_CHROMA_URL", chroma_server)
    a = MemoryStore(load_settings())
    assert a.mode == "server" and a.path is None
    mid = a.store("for problems involving the fridge, append a goal to close the fridge", details="(not (is_open fridge))")
    # a second replica: every store without a runtime's services opens its own client
    b = MemoryStore(load_settings())
    hit = b.recall("put the salmon in the fridge")[0]
    assert hit.entry.id == mid and hit.entry.details == "(not (is_open fridge))"
    assert not (tapas_home / "chroma").exists()  # nothing embedded was created
    b.forget(mid)
    assert a.recall("put the salmon in the fridge") == []
