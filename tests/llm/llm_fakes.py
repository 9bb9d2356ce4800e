"""Test helpers for tests/llm: a local fake LLM HTTP server (stdlib http.server on 127.0.0.1,
port 0) and reply builders in the OpenAI / Anthropic wire formats."""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable
from urllib.parse import parse_qs, urlsplit

SECRET = "sk-test-SECRET-0123456789abcdef"


@dataclass
class Recorded:
    method: str
    path: str
    query: dict[str, list[str]]
    headers: dict[str, str]
    body: Any
    raw: bytes


@dataclass
class Reply:
    status: int = 200
    body: Any = None  # dict -> JSON; str/bytes -> as is
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0  # sleep before answering
    trickle_s: float = 0.0  # send headers, then one byte per 50 ms for this long


class FakeServer:
    """Answers POSTs with queued :class:`Reply` objects (or a function of the request)."""

    def __init__(self) -> None:
        self.requests: list[Recorded] = []
        self.replies: deque[Reply | Callable[[Recorded], Reply]] = deque()
        self.stop = threading.Event()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:  # keep test output clean
                pass

            def do_POST(self) -> None:  # noqa: N802
                n = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(n) if n else b""
                try:
                    body = json.loads(raw) if raw else None
                except ValueError:
                    body = None
                parts = urlsplit(self.path)
                rec = Recorded("POST", parts.path, parse_qs(parts.query), {k.lower(): v for k, v in self.headers.items()}, body, raw)
                outer.requests.append(rec)
                reply = outer.replies.popleft() if outer.replies else Reply(500, {"error": {"message": "no reply queued"}})
                if callable(reply):
                    reply = reply(rec)
                try:
                    outer._answer(self, reply)
                except OSError:  # the client gave up (timeout tests)
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.httpd.block_on_close = False
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def queue(self, *replies: Reply | Callable[[Recorded], Reply]) -> "FakeServer":
        self.replies.extend(replies)
        return self

    def _answer(self, h: BaseHTTPRequestHandler, r: Reply) -> None:
        if r.delay_s:
            self.stop.wait(r.delay_s)
        if isinstance(r.body, (dict, list)):
            payload = json.dumps(r.body).encode()
        elif isinstance(r.body, str):
            payload = r.body.encode()
        else:
            payload = r.body or b""
        h.send_response(r.status)
        h.send_header("Content-Type", "application/json")
        for k, v in r.headers.items():
            h.send_header(k, v)
        if r.trickle_s:
            h.send_header("Content-Length", str(10_000_000))
            h.end_headers()
            end = time.monotonic() + r.trickle_s
            while time.monotonic() < end and not self.stop.is_set():
                h.wfile.write(b" ")
                h.wfile.flush()
                time.sleep(0.05)
            h.close_connection = True
            return
        h.send_header("Content-Length", str(len(payload)))
        h.end_headers()
        h.wfile.write(payload)

    def close(self) -> None:
        self.stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()


# -- provider-shaped replies ------------------------------------------------------------------


def openai_text(text: str, *, prompt_tokens: int = 12, completion_tokens: int = 5, model: str = "m1", finish: str = "stop") -> Reply:
    return Reply(
        200,
        {
            "id": "chatcmpl-1",
            "object": "chat.completion",
            "model": model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": finish}],
            "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens, "total_tokens": prompt_tokens + completion_tokens},
        },
    )


def openai_tools(calls: list[tuple[str, str, str]], *, finish: str = "tool_calls", content: str | None = None) -> Reply:
    """calls: (id, name, arguments JSON string)."""
    return Reply(
        200,
        {
            "id": "chatcmpl-2",
            "model": "m1",
            "choices": [
                {
                    "index": 0,
                    "message": {
                        "role": "assistant",
                        "content": content,
                        "tool_calls": [
                            {"id": cid, "type": "function", "function": {"name": name, "arguments": args}} for cid, name, args in calls
                        ],
                    },
                    "finish_reason": finish,
                }
            ],
            "usage": {"prompt_tokens": 30, "completion_tokens": 9, "total_tokens": 39},
        },
    )


def openai_error(status: int, message: str, *, code: str | None = None, headers: dict | None = None) -> Reply:
    return Reply(status, {"error": {"message": message, "type": "invalid_request_error", "code": code}}, headers=headers or {})


def anthropic_reply(content: list[dict], *, stop: str = "end_turn", input_tokens: int = 20, output_tokens: int = 7) -> Reply:
    return Reply(
        200,
        {
            "id": "msg_01",
            "type": "message",
            "role": "assistant",
            "model": "claude-test",
            "content": content,
            "stop_reason": stop,
            "stop_sequence": None,
            "usage": {"input_tokens": input_tokens, "output_tokens": output_tokens},
        },
    )


def anthropic_error(status: int, kind: str, message: str, headers: dict | None = None) -> Reply:
    return Reply(status, {"type": "error", "error": {"type": kind, "message": message}}, headers=headers or {})
