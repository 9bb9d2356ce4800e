"""LLM mode end to end over real stdio, once per real backend, against a local fake provider.

The server runs as `python -m tapas_mcp` with TAPAS_LLM_PROVIDER = openai / azure / anthropic pointing
at a fake HTTP server on 127.0.0.1 that speaks that provider's wire format. The fake's replies are
scripted (generator: fenced UP code; critic: a JSON verdict): this proves the wiring, never capability.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN
from tests.server.test_stdio import _read_until, _rpc

KEY = "sk-test-not-a-real-key-1234567890"


def _reply_text(system: str) -> str:
    if "**Critic**" in system:
        return '{"score": 0.9, "feedback": "complete and coherent"}'
    return "Here is the domain.\n```python\n" + BLOCKSWORLD_DOMAIN + "\n```\n"


class _Fake(BaseHTTPRequestHandler):
    provider = "openai"
    seen: list[dict] = []

    def log_message(self, *args):  # keep the test output clean
        pass

    def do_POST(self):  # noqa: N802 - http.server API
        body = json.loads(self.rfile.read(int(self.headers.get("content-length", "0"))))
        self.seen.append({"path": self.path, "headers": {k.lower(): v for k, v in self.headers.items()},
                          "body": body})
        if self.provider == "anthropic":
            system = body.get("system", "")
            system = system if isinstance(system, str) else " ".join(b.get("text", "") for b in system)
            out = {"id": "msg_1", "type": "message", "role": "assistant", "model": body["model"],
                   "content": [{"type": "text", "text": _reply_text(system)}], "stop_reason": "end_turn",
                   "usage": {"input_tokens": 100, "output_tokens": 50}}
        else:
            system = body["messages"][0]["content"] if body["messages"][0]["role"] == "system" else ""
            out = {"id": "chatcmpl-1", "object": "chat.completion", "model": body.get("model", "dep"),
                   "choices": [{"index": 0, "message": {"role": "assistant", "content": _reply_text(system)},
                                "finish_reason": "stop"}],
                   "usage": {"prompt_tokens": 100, "completion_tokens": 50, "total_tokens": 150}}
        data = json.dumps(out).encode()
        self.send_response(200)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)


@pytest.mark.parametrize("provider", ["openai", "azure", "anthropic"])
def test_generate_domain_from_description_over_stdio(provider, tmp_path):
    handler = type(f"Fake_{provider}", (_Fake,), {"provider": provider, "seen": []})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{httpd.server_address[1]}" + ("/v1" if provider == "openai" else "")
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(tmp_path / "home"), "TAPAS_LLM_PROVIDER": provider, "TAPAS_LLM_BASE_URL": base,
                "TAPAS_LLM_MODEL": "test-model", "TAPAS_LLM_API_KEY": KEY, "TAPAS_LLM_DEPLOYMENT": "dep",
                "TAPAS_LLM_API_VERSION": "2024-10-21", "TAPAS_LLM_MAX_RETRIES": "0"})
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    lines: list[bytes] = []
    try:
        _rpc(proc, {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
            "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "t", "version": "0"}}})
        _read_until(proc, 1, lines)
        _rpc(proc, {"jsonrpc": "2.0", "method": "notifications/initialized"})
        _rpc(proc, {"jsonrpc": "2.0", "id": 2, "method": "tools/call", "params": {
            "name": "generate_domain",
            "arguments": {"description": "Blocks on a table; a robot hand picks up, puts down, stacks, unstacks."}}})
        res = _read_until(proc, 2, lines)["result"]
        out = res["structuredContent"]
        assert not res.get("isError"), out
        assert out["accepted"] and out["mode"] == "llm" and out["version"] == 1, out
        assert {a["name"] for a in out["summary"]["actions"]} == {"pickup", "putdown", "stack", "unstack"}
        assert out["llm_usage"]["calls"] == 2 and out["llm_usage"]["input_tokens"] == 200
        assert KEY not in json.dumps(res)
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        httpd.shutdown()
    seen = handler.seen
    assert len(seen) == 2
    if provider == "openai":
        assert seen[0]["path"] == "/v1/chat/completions"
        assert seen[0]["headers"]["authorization"] == f"Bearer {KEY}"
        assert seen[0]["body"]["model"] == "test-model" and seen[0]["body"]["temperature"] == 0.0
    elif provider == "azure":
        assert seen[0]["path"] == "/openai/deployments/dep/chat/completions?api-version=2024-10-21"
        assert seen[0]["headers"]["api-key"] == KEY
    else:
        assert seen[0]["path"] == "/v1/messages"
        assert seen[0]["headers"]["x-api-key"] == KEY and seen[0]["headers"]["anthropic-version"]
        assert seen[0]["body"]["max_tokens"] > 0
