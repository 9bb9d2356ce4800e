"""Load over streamable HTTP: 20 concurrent MCP clients (mcp.Client), one workspace each, against the
real server process; then a concurrency limit of 1 under a burst of heavy calls (structured "busy").

Latency figures are printed (run with -s) and reported by ``tapas-mcp bench reliability``; nothing here
asserts on time.
"""

from __future__ import annotations

import json

from tapas_bench.reliability import main
from tapas_bench.reliability.load import run_load


def test_twenty_clients_no_result_crosses_workspaces(tmp_path):
    out = run_load(tmp_path, clients=20, max_concurrency=8)
    print(json.dumps(out, indent=1))
    assert out["server_alive"]
    assert out["problems"] == []
    assert out["distinct_workspaces"] == 20
    for tool in ("generate_domain", "generate_initial_state", "generate_goal", "solve", out["translate_tool"]):
        assert out["latency"][tool]["n"] == 20, tool


def test_concurrency_limit_answers_busy_instead_of_collapsing(tmp_path, capsys):
    """Through ``tapas-mcp bench reliability --only busy`` (so the benchmark's report path is covered)."""
    assert main(["--only", "busy", "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "busy: max_concurrency 1, 6 concurrent heavy calls" in printed and "result: all clean" in printed
    assert "busy:" in (tmp_path / "out" / "reliability.md").read_text()
    out = json.loads((tmp_path / "out" / "reliability.json").read_text())["busy"]
    assert out["server_alive"]
    assert out["ran"] >= 1 and out["busy"] >= 1, out
    err = out["busy_error"]
    assert err["code"] == "busy" and "busy" in err["message"] and err["hint"]
    # the refused calls changed nothing and the server still serves light and heavy calls
    assert out["domain_version_after"] == 1
    assert out["light_call_ok"] and out["heavy_call_after"] == "solved"
