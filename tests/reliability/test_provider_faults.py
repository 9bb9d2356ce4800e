"""LLM provider faults through a real agent tool call over HTTP.

The server runs with TAPAS_LLM_PROVIDER=openai against a local fake provider (tests/llm/llm_fakes.py)
that times out, rate-limits (429 + Retry-After), fails (500/503), sends malformed or empty JSON, cuts a
tool call or a code block at max_tokens, or trickles an answer that never ends. generate_domain with a
`description` must: stop after a bounded number of provider requests (counted at the fake), fail with
a clear structured code, leave the workspace at its last good version, and never show the API key.
"""

from __future__ import annotations

import json

from tapas_bench.reliability.faults import FAULT_RETRIES, run_connect_faults, run_faults

EXPECTED = {
    "read_timeout": "llm_timeout",
    "never_ends": "llm_timeout",
    "http_429_retry_after": "llm_unavailable",
    "http_500": "llm_unavailable",
    "malformed_json": "llm_bad_response",
    "not_json_html": "llm_bad_response",
    "empty_body": "llm_bad_response",
    "truncated_tool_call": "llm_bad_response",
    "truncated_text": "invalid",  # a result with status invalid: no code block after the bounded fix rounds
}


def test_provider_faults_are_bounded_and_leave_the_workspace_alone(tmp_path):
    out = run_faults(tmp_path)
    for row in out["rows"]:
        print(json.dumps(row))
    assert out["server_alive"] and not out["key_in_server_log"]
    rows = {r["case"]: r for r in out["rows"]}
    attempts = FAULT_RETRIES + 1
    for name, code in EXPECTED.items():
        r = rows[name]
        assert r["outcome"] == "error" and r["code"] == code, r
        assert r["domain_version"] == r["last_good"], r  # nothing committed by a failed call
        assert not r["key_leaked"], r
        assert r["message"] or code == "invalid", r
    for name in ("read_timeout", "never_ends", "http_429_retry_after", "http_500"):
        assert rows[name]["provider_requests"] == attempts, rows[name]  # retried, and only up to the limit
        assert f"after {attempts} attempt" in rows[name]["message"]
    for name in ("malformed_json", "not_json_html", "empty_body", "truncated_tool_call"):
        assert rows[name]["provider_requests"] == 1, rows[name]  # a 200 with garbage is not retried blindly
    assert rows["truncated_text"]["provider_requests"] <= 4  # the generator's bounded fix rounds
    # Retry-After: 1 is honoured between attempts (a lower bound: load can only make it longer)
    assert all(g >= 0.9 for g in rows["http_429_retry_after"]["gaps_s"]), rows["http_429_retry_after"]
    # recoverable faults: the retry succeeds and commits exactly one new version
    for name in ("http_429_then_ok", "http_503_then_ok"):
        r = rows[name]
        assert r["outcome"] == "ok", r
        assert r["new_version"] and r["domain_version"] == r["last_good"] > 1, r
    assert rows["http_503_then_ok"]["provider_requests"] == 4  # 2 failures + generator + critic
    assert out["survived"] == out["cases"]


def test_provider_unreachable(tmp_path):
    out = run_connect_faults(tmp_path)
    for row in out["rows"]:
        print(json.dumps(row))
    rows = {r["case"]: r for r in out["rows"]}
    for name in ("connect_timeout", "connect_refused"):
        r = rows[name]
        assert r["survived"] and r["code"] in ("llm_timeout", "llm_unavailable"), r
        assert r["provider_requests"] == FAULT_RETRIES + 1, r
    assert rows["connect_timeout"]["code"] == "llm_timeout"
