"""Cancellation and a bounded soak against the real HTTP server.

A call that started a sandbox job (an endless loop, 120 s limits) or a planner (optimal search on a
hard blocksworld) is cancelled every way a client can (notifications/cancelled, DELETE of the session,
mcp.Client cancellation in the 2026-07-28 and the legacy protocol, the client process killed): the
job's processes (found by a /proc scan) must be gone within a few seconds, not at the 120 s limit.

The soak (~60 s here, longer via ``tapas-mcp bench reliability --soak-s``) mixes every kind of call
and checks, once idle, that no job process, temp file or home file was left behind and that RSS
stayed bounded (generous bounds; the figures are printed and reported by the benchmark).
"""

from __future__ import annotations

import json

from tapas_bench.reliability.cancel import run_cancel, run_cancel_queued, run_soak


def test_cancel_and_disconnect_stop_the_jobs(tmp_path):
    out = run_cancel(tmp_path)
    for row in out["rows"]:
        print(json.dumps(row))
    assert out["server_alive"]
    for row in out["rows"]:
        assert row["jobs"] >= 1, row  # the call really started a job
        assert row["left"] == [], row  # and it is gone (wait_gone allows 15 s; the limits were 120 s)
        assert row.get("client_alive", True), row
    assert {r["case"] for r in out["rows"]} >= {"sandbox/client-killed", "planner/client-cancel-2026"}
    assert out["domain_version_after"] == 1  # the cancelled submissions committed nothing


def test_cancel_while_waiting_for_a_worker(tmp_path):
    """Regression: the zygote lost a cancel that arrived in the same read as its job, so a call
    cancelled while queued ran its job to the 120 s wall limit and blocked the only worker."""
    out = run_cancel_queued(tmp_path)
    print(json.dumps(out))
    assert out["first_job_gone"] and out["lingering_jobs"] == [], out
    assert out["next_call_ok"]


def test_soak_leaks_nothing(tmp_path):
    out = run_soak(tmp_path, duration_s=30, clients=3)
    print(json.dumps(out, indent=1))
    assert out["server_alive"] and out["unexpected"] == [], out["unexpected"]
    assert out["calls"] >= 20
    assert out["leaked_jobs"] == []
    assert out["procs_end"] <= out["procs_start"]  # the zygotes, nothing more
    assert out["tmp_leaked"] == [] and out["home_new_files"] == []
    assert out["rss_growth_mb"] < 150, out  # generous: a leak per call would show far more over a soak
    assert out["procs_after_stop"] == []  # SIGTERM takes the whole process tree down
