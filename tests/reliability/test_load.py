"""Load over streamable HTTP: 20 concurrent MCP clients (mcp.Client), one workspace each, against the
real server process; then a concurrency limit of 1 under a burst of heavy calls (structured "busy").

Latency figures are printed (run with -s) and reported by ``tapas-mcp bench reliability``; nothing here
asserts on time.
"""

from __future__ import annotations

import json

from tapas_mcp.bench.reliability import run_busy, run_load


def test_twenty_clients_no_result_crosses_workspaces(tmp_path):
    out = run_load(tmp_path, clients=20, max_concurrency=8)
    print(json.dumps(out, indent=1))
    assert out["server_alive"]
    assert out["problems"] == []
    assert out["distinct_workspaces"] == 20
    for tool in ("generate_domain", "generate_initial_state", "generate_goal", "solve", out["translate_tool"]):
        assert out["latency"][tool]["n"] == 20, tool


def test_concurrency_limit_answers_busy_instead_of_collapsing(tmp_path):
    out = run_busy(tmp_path, calls=6, hold_s=4)
    print(json.dumps(out, indent=1))
    assert out["server_alive"]
    assert out["ran"] >= 1 and out["busy"] >= 1, out
    err = out["busy_error"]
    assert err["code"] == "busy" and "busy" in err["message"] and err["hint"]
    # the refused calls changed nothing and the server still serves light and heavy calls
    assert out["domain_version_after"] == 1
    assert out["light_call_ok"] and out["heavy_call_after"] == "solved"
