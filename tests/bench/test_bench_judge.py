"""``tapas-mcp bench judge`` from files: a barman-style and a termes-style plan against the real
LLM+P ground truth (the sandboxed validator and model build of a throw-away runtime; no LLM)."""

from __future__ import annotations

import json

import pytest

from tapas_mcp.bench import BENCHMARKS
from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.bench.judge import main
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem


def _files(tmp_path, llmp_dir, domain: str, n: int, reshape, rename: dict[str, str] | None = None):
    """MODEL.json (the ground truth written as UP code, objects renamed by ``rename``) and
    PLAN.json (the ground truth's plan reshaped by ``reshape``, objects renamed too)."""
    d = llmp_dir / domain
    dom, prob = (d / "domain.pddl").read_text(), (d / "problems" / f"p{n:02d}.pddl").read_text()
    code = ground_truth_code(dom, prob, name=domain)
    rename = rename or {}
    init = code.initial_state
    for old, new in rename.items():
        init = init.replace(f"Object('{old}',", f"Object('{new}',")
    model = tmp_path / "model.json"
    model.write_text(json.dumps({"domain": code.domain, "initial_state": init, "goal": code.goal}))
    parsed = load_pddl(dom, prob)
    res = solve_problem(parsed.problem, timeout_s=120, names=parsed.names)
    assert res.status == "solved"
    rows = [reshape(s.action, [rename.get(a, a) for a in s.args]) for s in res.plan]
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps([{"action": r[0], "args": r[1:]} for r in rows]))
    return model, plan, res.plan


def _run(capsys, *argv) -> tuple[int, dict]:
    rc = main(list(argv))
    out = capsys.readouterr().out
    return rc, (json.loads(out) if rc == 0 and "--json" in argv else {})


def test_registered_as_a_bench_subcommand():
    assert BENCHMARKS["judge"][0] == "tapas_mcp.bench.judge"


def test_barman_style_plan_from_files(tmp_path, llmp_dir, capsys):
    def reshape(action, args):  # clean_shot(shot, hand, hand): no beverage
        return ["clean_shot", args[0], *args[2:]] if action == "clean-shot" else [action.replace("-", "_"), *args]

    # the model calls the hands left_hand/right_hand: mapped by the model's facts (built in the sandbox)
    model, plan, truth = _files(tmp_path, llmp_dir, "barman", 1, reshape, {"left": "left_hand", "right": "right_hand"})
    rc, got = _run(capsys, "--data", str(llmp_dir), "--domain", "barman", "--problem", "p01",
                   "--model", str(model), "--plan", str(plan), "--json")
    assert rc == 0
    assert got["verdict"] == "ok", got["reason"]
    assert got["method"] == "steps"
    assert got["mapping"]["objects"] == {"left_hand": "left", "right_hand": "right"}
    assert got["mapped_plan"] == [s.text() for s in truth]
    assert any(p["filled"] for p in got["mapping"]["per_step"])


def test_termes_style_plan_from_files(tmp_path, llmp_dir, capsys):
    def reshape(action, args):  # one move for move/move-up/move-down; no numb arguments
        pos = [a for a in args if a.startswith("pos-")]
        return ["move" if action.startswith("move") else action.replace("-", "_"), *pos]

    model, plan, truth = _files(tmp_path, llmp_dir, "termes", 1, reshape)
    rc, got = _run(capsys, "--data", str(llmp_dir), "--domain", "termes", "--problem", "1",
                   "--model", str(model), "--plan", str(plan), "--json")
    assert rc == 0 and got["verdict"] == "ok", got.get("reason")
    assert got["mapped_plan"] == [s.text() for s in truth]
    # an invalid plan (its last step left out) is judged, not refused: exit 0, verdict invalid_plan
    steps = json.loads(plan.read_text())
    plan.write_text(json.dumps(steps[:-1]))
    rc, got = _run(capsys, "--data", str(llmp_dir), "--domain", "termes", "--problem", "p01",
                   "--model", str(model), "--plan", str(plan), "--json")
    assert rc == 0 and got["verdict"] == "invalid_plan" and got["reason"]
    # the plain output: the verdict first, then the mapping as JSON
    rc = main(["--data", str(llmp_dir), "--domain", "termes", "--problem", "p01", "--model", str(model),
               "--plan", str(plan)])
    text = capsys.readouterr().out
    assert rc == 0 and text.startswith("invalid_plan  termes p01") and '"mapping"' in text


def test_pddl_model_and_plan_texts_accepted(tmp_path, llmp_dir, capsys):
    d = llmp_dir / "blocksworld"
    model = tmp_path / "m.json"
    model.write_text(json.dumps({"domain": (d / "domain.pddl").read_text(),
                                 "initial_state": (d / "problems" / "p02.pddl").read_text(), "goal": ""}))
    plan = tmp_path / "p.json"
    plan.write_text(json.dumps(["unstack(b1)", "putdown(b1)", "(unstack b3)", "stack(b3)", "pickup(b2)",
                                "stack(b2)"]))
    rc, got = _run(capsys, "--data", str(llmp_dir), "--domain", "blocksworld", "--problem", "p02",
                   "--model", str(model), "--plan", str(plan), "--json")
    assert rc == 0 and got["verdict"] == "ok" and got["method"] == "steps"
    assert got["mapped_plan"][-1] == "stack(b2, b3)"


@pytest.mark.parametrize("bad, said", [
    ({"model": "{not json"}, "is not JSON"),
    ({"model": json.dumps({"domain": "x"})}, "lacks initial_state, goal"),
    ({"plan": json.dumps({"steps": []})}, "must hold a list of steps"),
    ({"plan": json.dumps([{"action": "move", "args": [1]}])}, "'args' must be a list"),
    ({"problem": "p99"}, "has no problem p99"),
    ({"domain": "nowhere"}, "unknown domain"),
])
def test_bad_input_is_a_clear_error(tmp_path, llmp_dir, capsys, bad, said):
    model, plan = tmp_path / "m.json", tmp_path / "p.json"
    model.write_text(bad.get("model", json.dumps({"domain": "d", "initial_state": "i", "goal": "g"})))
    plan.write_text(bad.get("plan", "[]"))
    rc = main(["--data", str(llmp_dir), "--domain", bad.get("domain", "blocksworld"),
               "--problem", bad.get("problem", "p02"), "--model", str(model), "--plan", str(plan)])
    err = capsys.readouterr().err
    assert rc == 2 and said in err, err
