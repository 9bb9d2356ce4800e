"""LLM provider faults (the local fake provider of tests/llm/llm_fakes.py): timeouts, errors, bad
replies, refused and hanging connections; the server survives and the key never reaches its log."""

from __future__ import annotations

import json
import os
import re
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

from tapas_bench import REPO
from tapas_bench.reliability.server import RawSession, ServerProc, bw_domain, free_port, structured


def _fakes():
    """tests/llm/llm_fakes.py (a repository checkout is needed for this scenario)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from tests.llm import llm_fakes  # after the sys.path change above: the test suite's fake provider

    return llm_fakes


FAULT_TIMEOUT_S = 1.0
FAULT_RETRIES = 2


def _good_reply(fk, rec) -> Any:
    system = ""
    msgs = (rec.body or {}).get("messages") or []
    if msgs and msgs[0].get("role") == "system":
        system = msgs[0].get("content") or ""
    if "**Critic**" in system:
        return fk.openai_text('{"score": 0.9, "feedback": "complete and coherent"}')
    tag = os.urandom(6).hex()  # a fresh comment: a new version, not "unchanged"
    return fk.openai_text("Here is the domain.\n```python\n" + bw_domain() + f"\n# llm {tag}\n```\n")


def fault_cases(fk) -> dict[str, Any]:
    """name -> (reply for attempt n (0-based), expected outcome: 'error' or 'ok')."""
    trunc_code = "```python\nfrom unified_planning.shortcuts import *\nBlock = UserType(\"Blo"
    return {
        "read_timeout": (lambda n, rec: fk.Reply(200, {}, delay_s=FAULT_TIMEOUT_S + 3), "error"),
        "http_429_retry_after": (lambda n, rec: fk.openai_error(429, "slow down", headers={"Retry-After": "1"}),
                                 "error"),
        "http_429_then_ok": (lambda n, rec: fk.openai_error(429, "slow down", headers={"Retry-After": "1"})
                             if n == 0 else _good_reply(fk, rec), "ok"),
        "http_500": (lambda n, rec: fk.openai_error(500, "internal"), "error"),
        "http_503_then_ok": (lambda n, rec: fk.openai_error(503, "overloaded") if n < 2 else _good_reply(fk, rec),
                             "ok"),
        "malformed_json": (lambda n, rec: fk.Reply(200, '{"choices": [{"message": {"content": "x"'), "error"),
        "not_json_html": (lambda n, rec: fk.Reply(200, "<html>gateway</html>", headers={}), "error"),
        "empty_body": (lambda n, rec: fk.Reply(200, ""), "error"),
        "truncated_tool_call": (lambda n, rec: fk.openai_tools([("c1", "submit", '{"code": "from unified_pla')],
                                                              finish="length"), "error"),
        "truncated_text": (lambda n, rec: fk.openai_text(trunc_code, finish="length"), "error"),
        "never_ends": (lambda n, rec: fk.Reply(200, None, trickle_s=60), "error"),
    }


def run_faults(workdir: Path, *, only: list[str] | None = None) -> dict:
    """generate_domain(description=...) in LLM mode against a faulty fake provider: bounded attempts
    (counted at the fake), a structured error, and the workspace still at its last good version."""
    fk = _fakes()
    fake = fk.FakeServer()
    cases = fault_cases(fk)
    names = only or list(cases)
    env = {"TAPAS_LLM_PROVIDER": "openai", "TAPAS_LLM_BASE_URL": fake.url + "/v1", "TAPAS_LLM_MODEL": "m1",
           "TAPAS_LLM_API_KEY": fk.SECRET, "TAPAS_LLM_TIMEOUT_S": str(FAULT_TIMEOUT_S),
           "TAPAS_LLM_MAX_RETRIES": str(FAULT_RETRIES), "TAPAS_LLM_RETRY_MAX_WAIT_S": "10"}
    rows: list[dict] = []
    try:
        with ServerProc(Path(workdir) / "home", env_extra=env) as srv:
            s = RawSession(srv.port)
            s.open()
            ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
            last_good = 1
            for name in names:
                reply_for, expect = cases[name]
                counter = {"n": 0, "times": []}
                lock = threading.Lock()

                def answer(rec, reply_for=reply_for, counter=counter, lock=lock):
                    with lock:
                        n = counter["n"]
                        counter["n"] += 1
                        counter["times"].append(time.monotonic())
                    return reply_for(n, rec)

                fake.replies.clear()
                fake.queue(*[answer] * 100)
                t0 = time.perf_counter()
                res = s.tool("generate_domain", {"workspace": ws, "reason": name,
                                                 "description": f"blocks world, case {name}"}, timeout=180)
                dt = time.perf_counter() - t0
                data = structured(res)
                view = structured(s.tool("get_workspace", {"workspace": ws}))
                version = (view.get("versions") or {}).get("domain")
                ok = bool(not res.get("isError") and data.get("accepted"))
                new_version = ok and int(data["version"]) == last_good + 1
                if ok:
                    last_good = int(data["version"])
                gaps = [round(b - a, 2) for a, b in zip(counter["times"], counter["times"][1:])]
                code = (data.get("error") or {}).get("code")
                if not ok and not code:  # a result that was not accepted: its own status says why
                    code = data.get("status") or ("not_accepted" if data.get("accepted") is False else None)
                rows.append({
                    "case": name, "expected": expect, "outcome": "ok" if ok else "error", "code": code,
                    "message": ((data.get("error") or {}).get("message") or "")[:200],
                    "provider_requests": counter["n"], "gaps_s": gaps, "seconds": round(dt, 2),
                    "domain_version": version, "last_good": last_good, "new_version": new_version,
                    "key_leaked": fk.SECRET in json.dumps(res),
                    "survived": (ok == (expect == "ok")) and version == last_good and fk.SECRET not in json.dumps(res),
                })
            alive = srv.proc.poll() is None
            leaked_in_log = fk.SECRET in srv.stderr()
    finally:
        fake.close()
    return {"cases": len(rows), "survived": sum(r["survived"] for r in rows), "server_alive": alive,
            "key_in_server_log": leaked_in_log, "rows": rows,
            "max_retries": FAULT_RETRIES, "timeout_s": FAULT_TIMEOUT_S}


class _BlackHole:
    """A listening socket whose accept queue is full: new connections hang in SYN (connect timeout)."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(0)
        self.port = self.sock.getsockname()[1]
        self.fillers = []
        for _ in range(3):
            c = socket.socket()
            c.setblocking(False)
            try:
                c.connect(("127.0.0.1", self.port))
            except BlockingIOError:
                pass
            self.fillers.append(c)
        time.sleep(0.2)

    def close(self) -> None:
        for c in self.fillers:
            c.close()
        self.sock.close()


def run_connect_faults(workdir: Path, *, cases: tuple[str, ...] = ("connect_timeout", "connect_refused")) -> dict:
    """The provider address does not answer (full accept queue) or refuses (closed port)."""
    rows = []
    for name in cases:
        hole = _BlackHole() if name == "connect_timeout" else None
        port = hole.port if hole else free_port()  # free_port(): nothing listens there
        env = {"TAPAS_LLM_PROVIDER": "openai", "TAPAS_LLM_BASE_URL": f"http://127.0.0.1:{port}/v1",
               "TAPAS_LLM_MODEL": "m1", "TAPAS_LLM_API_KEY": "sk-test-connect-0000",
               "TAPAS_LLM_TIMEOUT_S": str(FAULT_TIMEOUT_S), "TAPAS_LLM_MAX_RETRIES": str(FAULT_RETRIES),
               "TAPAS_LLM_RETRY_MAX_WAIT_S": "10"}
        try:
            with ServerProc(Path(workdir) / name / "home", env_extra=env) as srv:
                s = RawSession(srv.port)
                s.open()
                ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
                t0 = time.perf_counter()
                res = s.tool("generate_domain", {"workspace": ws, "description": "blocks"}, timeout=180)
                dt = time.perf_counter() - t0
                data = structured(res)
                version = (structured(s.tool("get_workspace", {"workspace": ws})).get("versions") or {}).get("domain")
                err = data.get("error") or {}
                m = re.search(r"after (\d+) attempt", err.get("message") or "")
                rows.append({"case": name, "expected": "error", "outcome": "error" if res.get("isError") else "ok",
                             "code": err.get("code"), "message": (err.get("message") or "")[:200],
                             "provider_requests": int(m.group(1)) if m else None, "seconds": round(dt, 2),
                             "domain_version": version, "last_good": 1,
                             "survived": bool(res.get("isError")) and version == 1 and srv.proc.poll() is None})
        finally:
            if hole:
                hole.close()
    return {"cases": len(rows), "survived": sum(r["survived"] for r in rows), "rows": rows}
