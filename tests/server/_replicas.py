"""Start `serve --http --stateless` replicas as real processes over one store (the tests of
test_http_stateless.py, test_http_owners.py and tests/deploy), each with its scripted LLM replies, and
route a client's requests among them (:class:`Router`)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def replicas(plan: Mapping[str, tuple[Mapping[str, list], int, Mapping[str, str], list[str]]],
             store_env: Mapping[str, str], scripts_dir: Path, *, stateless: bool = True) -> Iterator[dict[str, int]]:
    """``{name: port}`` of one replica per ``plan`` entry ``name: (scripts, runs, env, flags)``:
    ``scripts`` (agent -> replies, repeated ``runs`` times) as its scripted LLM, ``env`` added to
    ``store_env``, ``flags`` added to the command line; all killed on exit. ``stateless=False``:
    ``serve --http`` with MCP sessions."""
    procs: list[subprocess.Popen] = []
    ports: dict[str, int] = {}
    try:
        for name, (scripts, runs, extra, flags) in plan.items():
            env: dict[str, Any] = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
            env.update(store_env)
            env.update({"TAPAS_SANDBOX_WORKERS": "1", "TAPAS_LLM_PROVIDER": "scripted", "TAPAS_LLM_MODEL": "scripted",
                        **extra})
            for agent, replies in scripts.items():
                path = scripts_dir / f"{name}-{agent}.json"
                path.write_text(json.dumps(list(replies) * runs))
                env[f"TAPAS_LLM_{agent.upper()}_SCRIPT"] = str(path)
            ports[name] = free_port()
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "tapas_mcp", "serve", "--http", *(["--stateless"] if stateless else []),
                 "--port", str(ports[name]), *flags], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 90
        for port in ports.values():
            while True:
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=1).close()
                    break
                except OSError:
                    assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "a replica did not start"
                    time.sleep(0.2)
        yield ports
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=30)


class Router(httpx2.AsyncBaseTransport):
    """Sends each request where ``pick(method, n)`` says (``n``: the tools/call requests so far, this
    one included): a port, or ``(port, bearer token)``; logs ``(method, port, token)`` per request."""

    def __init__(self, pick) -> None:
        self.pick, self.log, self.inner, self.calls = pick, [], httpx2.AsyncHTTPTransport(), 0

    async def handle_async_request(self, request):
        body = json.loads(request.content or b"{}") if request.method == "POST" else {}
        method = body.get("method", request.method) if isinstance(body, dict) else "batch"
        if method == "tools/call":
            self.calls += 1
        target = self.pick(method, self.calls)
        port, token = target if isinstance(target, tuple) else (target, None)
        self.log.append((method, port, token))
        request.url = request.url.copy_with(port=port)
        request.headers["host"] = f"127.0.0.1:{port}"
        if token is not None:
            request.headers["authorization"] = f"Bearer {token}"
        return await self.inner.handle_async_request(request)

    async def aclose(self) -> None:
        await self.inner.aclose()
