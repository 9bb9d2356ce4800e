"""bench system: the --quick run executes every section and reports machine, versions and figures.

No timing assertions (figures vary with the machine's load); the test checks that every section ran,
printed its block and wrote JSON + Markdown, and that bad options are clear errors.
"""

from __future__ import annotations

import json

from tapas_bench import system


def test_quick_run_prints_every_section(tmp_path, capsys, llmp_dir):  # solves LLM+P problems: skipped without the data
    out = tmp_path / "out"
    rc = system.main(["--quick", "--out", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    for header in ("[solve]", "[sandbox]", "[stdio]", "[memory]", "[skills]"):
        assert header in printed, header
    assert "machine:" in printed and "cores" in printed and "GB RAM" in printed
    assert "unified-planning" in printed and "mcp 2" in printed and "pybullet" in printed
    assert "load average" in printed
    report = json.loads((out / "system.json").read_text())
    assert report["errors"] == {} and set(report["sections"]) == set(system.SECTIONS)
    s = report["sections"]
    assert s["solve"]["problems"] == 2 and s["solve"]["solved_both"] == 2 and s["solve"]["mcp_valid"] == 2
    assert {r["domain"] for r in s["solve"]["rows"]} == {"blocksworld", "grippers"}
    assert s["sandbox"]["zygote"]["n"] == 5 and s["sandbox"]["fresh"]["n"] == 2 and s["sandbox"]["fresh_over_zygote_p50"]
    assert s["stdio"]["stdio"]["get_workspace"]["n"] == 10 and s["stdio"]["inprocess"]["list_skills"]["n"] == 10
    assert [r["memories"] for r in s["memory"]["rows"]] == [100, 300]
    assert s["skills"]["pick_s"]["n"] == 3 and s["skills"]["kitchen_task_skills"] > 0
    assert all("load_avg" in v for v in s.values())
    md = (out / "system.md").read_text()
    assert "| measure | ours | baseline | ratio |" in md and "zygote fork vs fresh process" in md
    assert (out / "colour_tower.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_options_are_clear_errors(tmp_path, capsys):
    assert system.main(["--only", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown section" in capsys.readouterr().err
    assert system.main(["--only", "solve", "--domains", "chess", "--out", str(tmp_path)]) == 2
    assert "unknown domain" in capsys.readouterr().err
    assert system.main(["--only", "solve", "--limit", "0", "--out", str(tmp_path)]) == 2
    assert not (tmp_path / "system.json").exists()


def test_the_direct_baseline_runs_the_configuration_that_won_and_the_schedule_when_the_second_slot_won(monkeypatch):
    from tapas_mcp.planning.api import PORTFOLIO_SECOND, PORTFOLIO_STAGGER_S

    calls = []

    def fake(dom, prob, planner, timeout_s):
        calls.append((planner, timeout_s))
        return {"auto": (PORTFOLIO_STAGGER_S, "timeout"), PORTFOLIO_SECOND: (0.5, "solved")}.get(planner, (0.2, "solved"))

    monkeypatch.setattr(system, "_direct", fake)
    assert system._direct_schedule("d", "p", "fast-downward", 60.0) == (0.2, "solved", None)
    assert calls == [("fast-downward", 60.0)]
    calls.clear()
    assert system._direct_schedule("d", "p", PORTFOLIO_SECOND, 60.0) == (PORTFOLIO_STAGGER_S + 0.5, "solved", 0.5)
    assert calls == [("auto", PORTFOLIO_STAGGER_S), (PORTFOLIO_SECOND, 60.0 - PORTFOLIO_STAGGER_S)]


def test_the_direct_baseline_is_the_sandbox_jobs_own_work(monkeypatch):
    import tapas_mcp.planning.solver as solver

    seen = []
    monkeypatch.setattr(solver, "job_solve", lambda payload: seen.append(payload) or {"status": "solved"})
    _, status = system._direct("D", "P", "enhsp", 9.0)
    assert status == "solved" and seen == [{"domain": "D", "problem": "P", "planner": "enhsp", "timeout_s": 9.0}]
