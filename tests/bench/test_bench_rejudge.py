"""``tapas-mcp bench llmp --rejudge --out DIR`` on a small synthetic --out folder: the records'
plans are judged again with today's judge (no LLM, no planner run) and the report is rewritten."""

from __future__ import annotations

import json

from tapas_mcp.bench.llmp.cli import main
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem


def _record(domain: str, n: int, category: str, plan: list[list[str]] | None, **extra) -> dict:
    rec = {"schema": "tapas-bench-llmp/1", "config": "someone", "config_fingerprint": "x", "scripted": False,
           "kind": "problem", "domain": domain, "problem": n, "problem_id": f"p{n:02d}", "repetition": 1,
           "category": category, "success": category == "ok", "reason": "as judged back then",
           "solve_status": "solved", "plan_length": len(plan or []), "workspace": None,
           "mapping": {"method": "names"}, "failure": {"category": category, "detail": "as judged back then"},
           "llm_calls": 3, "tokens": 100, "wall_s": 1.0, "planner_s": 0.1}
    if plan is not None:
        rec["plan"] = [{"action": r[0], "args": r[1:]} for r in plan]
    return rec | extra


def test_rejudge_rewrites_records_and_report(tmp_path, llmp_dir, capsys):
    d = llmp_dir / "termes"
    truth = solve_problem(load_pddl((d / "domain.pddl").read_text(), (d / "problems" / "p01.pddl").read_text()).problem,
                          timeout_s=120).plan
    termes = [["move" if s.action.startswith("move") else s.action.replace("-", "_"),
               *[a for a in s.args if a.startswith("pos-")]] for s in truth]
    out = tmp_path / "run"
    recs = out / "records" / "someone"
    files = {
        "termes/p01-r1.json": _record("termes", 1, "unmappable", termes),
        "termes/p02-r1.json": _record("termes", 2, "unmappable", termes),  # another problem's plan: invalid there
        "termes/p03-r1.json": _record("termes", 3, "unmappable", None, workspace="ws_gone"),  # no plan anywhere
        "termes/p04-r1.json": _record("termes", 4, "formulation_error", None, solve_status=None),
        "termes/domain-r1.json": {"kind": "domain", "config": "someone", "domain": "termes", "category": "ok"},
    }
    for name, rec in files.items():
        (recs / name).parent.mkdir(parents=True, exist_ok=True)
        (recs / name).write_text(json.dumps(rec))
    before = {n: (recs / n).read_text() for n in ("termes/p04-r1.json", "termes/domain-r1.json",
                                                   "termes/p03-r1.json")}
    rc = main(["--rejudge", "--out", str(out), "--data", str(llmp_dir)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "2 records re-judged (2 changed, 1 kept)" in err
    ok = json.loads((recs / "termes/p01-r1.json").read_text())
    assert ok["category"] == "ok" and ok["success"] is True and ok["method"] == "steps"
    assert ok["rejudged"]["from"] == "unmappable" and "failure" not in ok and ok["reason"] is None
    assert ok["mapped_plan"] == [s.text() for s in truth]
    assert ok["llm_calls"] == 3  # everything but the verdict is kept
    bad = json.loads((recs / "termes/p02-r1.json").read_text())
    assert bad["category"] == "invalid_plan" and bad["success"] is False and bad["failure"]["category"] == "invalid_plan"
    assert bad["steps"]["verdict"] == "invalid_plan"
    for n, text in before.items():  # not solved, not a problem, no plan: untouched
        assert (recs / n).read_text() == text
    table = (out / "table.md").read_text()
    assert "budget" in table and (out / "records.json").is_file()
    # a second pass judges the same way: nothing changes
    assert main(["--rejudge", "--out", str(out), "--data", str(llmp_dir), "--quiet"]) == 0
    assert "2 records re-judged (0 changed, 1 kept)" in capsys.readouterr().err


def test_rejudge_needs_an_existing_run(tmp_path, llmp_dir, capsys):
    assert main(["--rejudge", "--data", str(llmp_dir)]) == 2
    assert "--rejudge needs --out" in capsys.readouterr().err
    assert main(["--rejudge", "--out", str(tmp_path / "none"), "--data", str(llmp_dir)]) == 2
    assert "no records/ folder" in capsys.readouterr().err


def test_rejudge_an_older_record_reads_the_plan_from_the_runs_workspace(tmp_path, llmp_dir, capsys):
    from tapas_mcp.cli import main as cli_main

    script, out = tmp_path / "script.json", tmp_path / "out"
    common = ["--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "2"]
    assert cli_main(["bench", "llmp", *common, "--write-gt-script", str(script)]) == 0
    assert cli_main(["bench", "llmp", *common, "--repetitions", "1", "--scripted", str(script), "--out", str(out),
                     "--timeout", "30", "--quiet"]) == 0
    path = out / "records" / "scripted" / "blocksworld" / "p02-r1.json"
    rec = json.loads(path.read_text())
    assert rec["category"] == "ok" and rec["plan"]
    # as written before records kept the plan, and judged otherwise back then
    plan = rec.pop("plan")
    rec.update(category="unmappable", success=False, reason="old judge")
    path.write_text(json.dumps(rec))
    capsys.readouterr()
    assert cli_main(["bench", "llmp", "--rejudge", "--out", str(out), "--data", str(llmp_dir)]) == 0
    assert "1 records re-judged (1 changed, 0 kept)" in capsys.readouterr().err
    again = json.loads(path.read_text())
    assert again["category"] == "ok" and again["success"] and again["method"] == "names"
    assert again["plan"] == plan and again["rejudged"]["from"] == "unmappable"
    assert "| scripted |" in (out / "table.md").read_text()
