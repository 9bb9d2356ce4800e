"""``tapas-mcp bench llmp`` / ``bench report`` end to end through the CLI, with a scripted LLM.

The scripted replies are the ground truth written as UP code (or deliberate variants of it): these
tests check the benchmark's *mechanics* (stages, agents, solve, mapping, ground-truth validation,
categories, cache/resume, reports), never a model's capability.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tapas_mcp.bench.common import (
    BenchError,
    ModelConfig,
    Progress,
    RecordCache,
    ScriptBook,
    expand_configs,
    parse_int_list,
    parse_model_spec,
)
from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.bench.llmp.dataset import Dataset, split_problem_text
from tapas_mcp.bench.llmp.script import ground_truth_script
from tapas_mcp.cli import main as cli_main

PNG = b"\x89PNG\r\n\x1a\n"


def _py(code: str) -> str:
    return f"Here is the code.\n```python\n{code}```\n"


def _clean_llm_env(monkeypatch, tmp_path):
    for k in list(__import__("os").environ):
        if k.startswith("TAPAS_LLM_") or k in ("TAPAS_CONFIG",):
            monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("TAPAS_HOME", str(tmp_path / "no-config-home"))


def _records(out) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (out / "records" / "scripted" / "blocksworld").glob("*.json")}


# ------------------------------------------------------------------------------------ end to end


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, llmp_dir):
    """One scripted run on blocksworld p01-p02 (1 repetition), run twice (the second must resume)."""
    root = tmp_path_factory.mktemp("llmp")
    script = root / "script.json"
    out = root / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "1-2",
                     "--write-gt-script", str(script)]) == 0
    argv = ["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "1-2",
            "--repetitions", "1", "--scripted", str(script), "--out", str(out), "--timeout", "30"]
    rc1 = cli_main(argv)
    first = {k: (out / "records" / "scripted" / "blocksworld" / f"{k}.json").read_bytes() for k in _records(out)}
    # the second run gets a script with no replies at all: any LLM call would fail the record
    empty = root / "empty.json"
    empty.write_text("{}")
    rc2 = cli_main([a if a != str(script) else str(empty) for a in argv])
    return {"out": out, "rc": (rc1, rc2), "first": first, "argv": argv}


def test_smoke_run_records(smoke):
    assert smoke["rc"][0] == 0
    recs = _records(smoke["out"])
    assert set(recs) == {"domain-r1", "p01-r1", "p02-r1"}
    dom = recs["domain-r1"]
    assert dom["kind"] == "domain" and dom["success"] and "InstantaneousAction" in dom["domain_code"]
    assert dom["probe_result"]["run"] and dom["probe_result"]["goal"] == "accepted"
    p1, p2 = recs["p01-r1"], recs["p02-r1"]
    for r in (p1, p2):
        assert r["category"] == "ok" and r["success"] and r["scripted"]
        assert r["validation"]["valid"] and r["validation"]["domain"] == "domain.pddl"
        assert r["llm_calls"] == 5  # initial state + critic, goal + critic, the plan-intent check
        assert {k: v["calls"] for k, v in r["llm_by_agent"].items()} == {
            "initial_state_generator": 1, "goal_generator": 1, "critic": 2, "intent_checker": 1}
        ic = r["intent_check"]
        assert (ic["verdict"], ic["rounds"], ic["revisions"], ic["violated"]) == ("satisfied", 1, 0, [])
        assert r["intent_check_cost"] == {"calls": 1, "tokens": r["llm_by_agent"]["intent_checker"]["tokens"]}
        assert r["without_check"]["llm_calls"] == 4
        assert r["without_check"]["tokens"] == r["tokens"] - r["intent_check_cost"]["tokens"]
        assert r["memories"] == {"applied": [], "declined": []}  # the paper's protocol: no procedural memory
        assert r["tokens"] > 0 and r["critic_iterations"] == 2
        assert r["upstream_requests"] == {"applied": 0, "rejected": 0, "failed": 0, "refused_recursion_limit": 0}
        assert r["planner"] and r["wall_s"] > 0
    # stage 2 started each problem from the stage-1 domain's shared domain (no fix was needed: version 1)
    for r in (p1, p2):
        assert r["shared_domain"] == {"name": "llmp-scripted-blocksworld-r1", "version": 1, "made_by": "stage 1",
                                      "changes": []}
    assert p1["goal_holds_initially"] and p1["plan_length"] == 0  # README anomaly 3: empty plan is valid
    assert p2["plan_length"] == 6 and p2["mapping"]["actions"]["unstack"] == "unstack(0,1)"


def test_rerun_resumes_from_cache_without_llm_calls(smoke):
    assert smoke["rc"][1] == 0
    now = {k: (smoke["out"] / "records" / "scripted" / "blocksworld" / f"{k}.json").read_bytes()
           for k in smoke["first"]}
    assert now == smoke["first"]  # nothing recomputed (an LLM call would have turned them into llm_error)


def test_reports_written(smoke):
    out = smoke["out"]
    table = (out / "table.md").read_text()
    assert "| Blocksworld | ✓ (1/1) | 100 (2/2) | 100 | 95 | 90 |" in table
    assert "Scripted run" in table and "GPT-4o (paper)" in table and "LLM+P (paper)" in table
    assert (out / "chart.png").read_bytes().startswith(PNG)
    data = json.loads((out / "records.json").read_text())
    assert len(data["records"]) == 3
    assert "## Shared domains" in table and "| scripted | blocksworld | 1 | 1 | stage 1 | 2 | 2 (100 %) | 0 / 0 |" in table


def test_report_rerenders_from_json(smoke, tmp_path, capsys):
    src = smoke["out"] / "records.json"
    assert cli_main(["bench", "report", "--in", str(src), "--out", str(tmp_path)]) == 0
    assert "| Blocksworld | ✓ (1/1) | 100 (2/2)" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "chart.png").read_bytes().startswith(PNG)
    assert "Failure categories" in capsys.readouterr().out


def test_report_merges_runs_and_refuses_overlaps(smoke, tmp_path, capsys):
    data = json.loads((smoke["out"] / "records.json").read_text())
    other = [dict(r, config="other") for r in data["records"]]
    (tmp_path / "other.json").write_text(json.dumps(other))
    assert cli_main(["bench", "report", "--in", str(smoke["out"]), "--in", str(tmp_path / "other.json"),
                     "--out", str(tmp_path / "merged"), "--no-chart"]) == 0
    assert "**other** (ours)" in (tmp_path / "merged" / "table.md").read_text()
    assert cli_main(["bench", "report", "--in", str(smoke["out"]), "--in", str(smoke["out"] / "records.json"),
                     "--out", str(tmp_path / "dup")]) == 2
    assert "both hold" in capsys.readouterr().err


def test_cache_refuses_other_settings_under_the_same_name(smoke, capsys):
    argv = smoke["argv"] + ["--probe", "none"]
    assert cli_main(argv) == 2
    assert "other settings" in capsys.readouterr().err


@pytest.fixture(scope="module")
def variants(tmp_path_factory, llmp_dir):
    """Failure categories and fitted names end to end: a generated domain whose actions are renamed
    (pickup -> Pick_Up) and whose stack parameters are swapped, then per problem one deliberate fault."""
    data = Dataset(llmp_dir)
    root = tmp_path_factory.mktemp("llmp-var")
    script = ground_truth_script(data, ["blocksworld"], [2, 3, 4, 5])
    dom = ground_truth_code(data.domain_pddl("blocksworld"), data.problem_pddl("blocksworld", 2)).domain
    dom = dom.replace("InstantaneousAction('pickup'", "InstantaneousAction('Pick_Up'")
    dom = dom.replace("InstantaneousAction('stack', {'ob': T_object, 'underob': T_object})",
                      "InstantaneousAction('stack', {'underob': T_object, 'ob': T_object})")
    assert "'Pick_Up'" in dom and "{'underob': T_object, 'ob': T_object}" in dom
    bw = script["blocksworld"]
    bw["domain_generator"] = _py(dom)
    # p02: an initial state that contradicts the description -> a plan valid in the model, not in the truth
    wrong = ground_truth_code(data.domain_pddl("blocksworld"), data.problem_pddl("blocksworld", 2)).initial_state
    lines = [ln for ln in wrong.splitlines() if "set_initial_value" not in ln]
    lines += ["problem.set_initial_value(f_arm_empty(), True)"]
    lines += [f"problem.set_initial_value(f_{p}(o_{b}), True)" for b in ("b1", "b2", "b3") for p in ("on_table", "clear")]
    bw["p02"]["initial_state_generator"] = _py("\n".join(lines) + "\n")
    # p03: one block named by the model itself -> mapped by its facts (and still validated)
    bw["p03"]["initial_state_generator"] = bw["p03"]["initial_state_generator"].replace("'b2'", "'top_block'")
    # p04: two blocks named by the model for the one ground-truth block left -> unmappable
    init4 = bw["p04"]["initial_state_generator"].replace("'b1'", "'block_one'")
    init4 = init4.replace("problem.add_objects([", "o_extra = Object('block_two', T_object)\nproblem.add_objects([o_extra, ")
    init4 = init4.replace("problem.set_initial_value(f_clear(o_b3), True)",
                          "problem.set_initial_value(f_clear(o_b3), True)\n"
                          "problem.set_initial_value(f_clear(o_extra), True)\n"
                          "problem.set_initial_value(f_on_table(o_extra), True)")
    bw["p04"]["initial_state_generator"] = init4
    bw["p04"]["goal_generator"] = bw["p04"]["goal_generator"].replace(
        "```\n", "problem.add_goal(f_on(o_extra, o_b1))\n```\n", 1)
    # p05: the provider fails -> llm_error
    bw["p05"]["goal_generator"] = {"raise": "llm_unavailable", "message": "scripted outage"}
    path = root / "script.json"
    path.write_text(json.dumps(script))
    out = root / "out"
    rc = cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "2-5",
                   "--repetitions", "1", "--scripted", str(path), "--out", str(out), "--quiet", "--no-report",
                   "--workers", "2"])
    return rc, _records(out)


def test_fitted_names_and_argument_order_validate(variants):
    rc, recs = variants
    assert rc == 0
    r = recs["p03-r1"]
    assert r["category"] == "ok", r["reason"]
    assert r["mapping"]["actions"]["pick_up"] == "pickup(0)"  # the model's PDDL lower-cases Pick_Up
    assert r["mapping"]["actions"]["stack"] == "stack(1,0)"  # identity failed in the ground truth, swap valid
    assert r["mapping_candidates_tried"] >= 2
    assert r["mapping"]["method"] == "structure" and r["mapping"]["objects"]["top_block"] == "b2"
    assert r["method"] == "structure" and "steps" not in r  # a renaming validated: no step search
    # the generated plan is kept (for --rejudge), in the model's own names
    assert len(r["plan"]) == r["plan_length"] and any("top_block" in s["args"] for s in r["plan"])
    assert r["mapping"]["objects_why"]["top_block"].startswith("structure: ")
    assert r["mapping"]["objects_why"]["b1"] == "name"


def test_invalid_plan_category(variants):
    r = variants[1]["p02-r1"]
    assert r["category"] == "invalid_plan" and not r["success"]
    assert r["solve_status"] == "solved" and r["validation"]["valid"] is False and r["reason"]
    assert r["steps"]["verdict"] == "invalid_plan"  # the step search found no valid completion either


def test_unmappable_category(variants):
    r = variants[1]["p04-r1"]
    assert r["category"] == "unmappable" and not r["success"]
    assert "block_one" in r["reason"] and "no injective assignment" in r["reason"]
    assert r["failure"]["category"] == "unmappable"


def test_llm_error_category(variants):
    r = variants[1]["p05-r1"]
    assert r["category"] == "llm_error" and not r["success"]
    assert "scripted outage" in r["reason"] and r["llm_calls"] >= 3  # init (+critic) ran, the goal call failed


def test_stage1_llm_error_propagates_without_further_calls(tmp_path, llmp_dir):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"grippers": {"domain_generator": {"raise": "llm_auth", "message": "bad key"}}}))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "grippers", "--problems", "1-2",
                     "--repetitions", "1", "--scripted", str(path), "--out", str(out), "--quiet"]) == 0
    recs = {p.stem: json.loads(p.read_text()) for p in (out / "records" / "scripted" / "grippers").glob("*.json")}
    assert recs["domain-r1"]["category"] == "llm_error" and "bad key" in recs["domain-r1"]["reason"]
    assert recs["domain-r1"]["domain_code"] is None
    for k in ("p01-r1", "p02-r1"):
        assert recs[k]["category"] == "llm_error" and recs[k]["llm_calls"] == 0
        assert "stage 1 produced no domain" in recs[k]["reason"]
    assert "| Grippers | ✗ (0/1) | 0 (0/2)" in (out / "table.md").read_text()


def test_gt_domain_stage2(tmp_path, llmp_dir):
    data = Dataset(llmp_dir)
    script = ground_truth_script(data, ["tyreworld"], [1], probe=False)
    del script["tyreworld"]["domain_generator"]  # --gt-domain: no domain generation at all
    path = tmp_path / "s.json"
    path.write_text(json.dumps(script))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "tyreworld", "--problems", "1",
                     "--repetitions", "1", "--stage", "2", "--gt-domain", "--scripted", str(path), "--out", str(out),
                     "--quiet", "--no-report"]) == 0
    rec = json.loads((out / "records" / "scripted" / "tyreworld" / "p01-r1.json").read_text())
    assert rec["category"] == "ok", rec["reason"]
    assert rec["domain_source"] == "ground_truth" and rec["llm_calls"] == 5  # 4 + the intent check
    assert rec["validation"]["domain"] == "domain_validation.pddl"
    assert rec["validation"]["strict_domain_pddl_valid"] is True
    assert not (out / "records" / "scripted" / "tyreworld" / "domain-r1.json").exists()
    assert rec["shared_domain"] is None  # the ground truth is not shared (nothing to fix in it)


def test_frozen_domain_keeps_each_problem_on_its_own_copy(tmp_path, llmp_dir):
    data = Dataset(llmp_dir)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(ground_truth_script(data, ["blocksworld"], [2], probe=False)))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "2",
                     "--repetitions", "1", "--probe", "none", "--frozen-domain", "--scripted", str(path),
                     "--out", str(out), "--quiet"]) == 0
    rec = json.loads((out / "records" / "scripted" / "blocksworld" / "p02-r1.json").read_text())
    assert rec["category"] == "ok" and rec["shared_domain"] is None, rec["reason"]
    assert "## Shared domains" not in (out / "table.md").read_text()


# ------------------------------------------------------------------------------------ errors, options


def test_no_llm_configured_exits_2_with_instructions(tmp_path, monkeypatch, capsys, llmp_dir):
    _clean_llm_env(monkeypatch, tmp_path)
    rc = cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no LLM is configured" in err and "TAPAS_LLM_PROVIDER" in err and "--scripted" in err
    assert not (tmp_path / "o").exists()


def test_stage2_without_stage1_domains_is_refused(tmp_path, capsys, llmp_dir):
    path = tmp_path / "s.json"
    path.write_text("{}")
    rc = cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "grippers", "--stage", "2",
                   "--scripted", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2 and "run --stage 1" in capsys.readouterr().err


@pytest.mark.parametrize("argv, msg", [
    (["--domains", "chess"], "unknown domain"),
    (["--problems", "5-2"], "runs backwards"),
    (["--model", "name=x,api_key=sk-123"], "not accepted on the command line"),
    (["--model", "name=x,colour=red"], "unknown key"),
    (["--retry", "bogus"], "unknown category"),
])
def test_bad_options(argv, msg, tmp_path, capsys):
    # the replay's outside domain as data: option errors are checked without the LLM+P copy in ../shared
    shutil.copytree(REPLAY / "rovers-lite", tmp_path / "data" / "rovers-lite")
    assert cli_main(["bench", "llmp", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "o"), *argv]) == 2
    assert msg in capsys.readouterr().err


def test_model_spec_maps_onto_llm_settings(monkeypatch):
    monkeypatch.setenv("MY_KEY", "k-123")
    cfg = parse_model_spec("name=mini,provider=openai,model=gpt-4o-mini,temperature=0.1,api_key_env=MY_KEY")
    env = cfg.env({"TAPAS_LLM_PROVIDER": "azure", "TAPAS_LLM_BASE_URL": "https://x.openai.azure.com",
                   "MY_KEY": "k-123"})
    assert env["TAPAS_LLM_PROVIDER"] == "openai" and env["TAPAS_LLM_MODEL"] == "gpt-4o-mini"
    assert env["TAPAS_LLM_TEMPERATURE"] == "0.1" and env["TAPAS_LLM_API_KEY"] == "k-123"
    assert "TAPAS_LLM_BASE_URL" not in env  # another provider: the inherited endpoint does not apply
    assert "k-123" not in json.dumps(cfg.describe({"MY_KEY": "k-123"}))
    temps = expand_configs([cfg], [0.0, 0.3])
    assert [c.name for c in temps] == ["mini@t0", "mini@t0.3"]
    assert temps[1].env({"MY_KEY": "k"})["TAPAS_LLM_TEMPERATURE"] == "0.3"
    assert temps[0].fingerprint({"MY_KEY": "k"}) != temps[1].fingerprint({"MY_KEY": "k"})
    with pytest.raises(BenchError):
        ModelConfig(name="x", api_key_env="UNSET_VAR_H3").env({})


def test_small_helpers(tmp_path):
    assert parse_int_list("1-3,7, 5") == [1, 2, 3, 5, 7]
    with pytest.raises(BenchError):
        parse_int_list("0-2")
    cache = RecordCache(tmp_path)
    cache.put({"a": 1}, "cfg/x", "dom", "p01-r1")
    assert cache.get("cfg/x", "dom", "p01-r1") == {"a": 1}
    assert not list(tmp_path.rglob("*.tmp"))
    (cache.path("cfg/x", "dom", "p02-r1")).write_text("{torn")
    assert cache.get("cfg/x", "dom", "p02-r1") is None  # unreadable -> recomputed
    prog = Progress(4, enabled=False)
    prog.update("a", cached=True)
    line = prog.update("b")
    assert "[2/4" in line and "ETA" in line
    book = ScriptBook({"*": {"critic": "c"}, "d": {"agent": ["one", "two"], "p1": {"agent": "special"}}})
    assert book.reply(("d", "p1"), "agent") == "special"
    assert [book.reply(("d", "p2"), "agent", "w")  for _ in range(2)] == ["one", "two"]
    assert book.reply(("d",), "critic") == "c"
    from tapas_mcp.llm.exceptions import LLMScriptExhausted

    with pytest.raises(LLMScriptExhausted):
        book.reply(("d", "p2"), "agent", "w")


def test_interrupted_write_leaves_nothing_half_written(tmp_path, monkeypatch):
    import os

    from tapas_mcp.bench import common

    target = tmp_path / "r.json"
    common.atomic_write_json(target, {"v": 1})

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        common.atomic_write_json(target, {"v": 2})
    assert json.loads(target.read_text()) == {"v": 1}  # the old version, whole
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temp file left


def test_split_problem_text():
    init, goal = split_problem_text("You have 3 blocks.\nb1 is clear.\nYour goal is to move the blocks.\nb2 on b3.\n")
    assert init.startswith("You have 3 blocks") and "Your goal" in init
    assert goal == "Your goal is to move the blocks.\nb2 on b3."


# ------------------------------------------------------------------------------------ data folders


def test_computed_anomalies_match_the_data_readme(llmp_dir):
    data = Dataset(llmp_dir)
    assert data.domain_names() == ["barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld"]
    dups = {(d, n): data.duplicate_of(d, n) for d in data.domain_names() for n in data.problems(d)
            if data.duplicate_of(d, n)}
    assert dups == {("storage", 12): 1, ("tyreworld", 9): 2}  # README anomalies 1 and 2 (the later one is flagged)
    holds = {(d, n) for d in data.domain_names() for n in data.problems(d) if data.goal_holds_initially(d, n)}
    assert holds == {("blocksworld", 1), ("grippers", 1), ("grippers", 20)}  # README anomaly 3


def test_upstream_flat_layout_is_read(tmp_path, llmp_dir):
    """``domains/<d>/{domain.*, pNN.*, p_example.*}`` as in Cranial-XIX/llm-pddl."""
    flat = tmp_path / "domains" / "blocksworld"
    flat.mkdir(parents=True)
    src = llmp_dir / "blocksworld"
    for f in ("domain.nl", "domain.pddl"):
        (flat / f).write_bytes((src / f).read_bytes())
    for n in (1, 2):
        for ext in ("nl", "pddl"):
            (flat / f"p{n:02d}.{ext}").write_bytes((src / "problems" / f"p{n:02d}.{ext}").read_bytes())
    for ext in ("nl", "pddl"):
        (flat / f"p_example.{ext}").write_bytes((src / "example" / f"p_example.{ext}").read_bytes())
    (tmp_path / "domains" / "notes").mkdir()  # not a domain folder: ignored
    data = Dataset(tmp_path / "domains")
    assert data.domain_names() == ["blocksworld"] and data.problems("blocksworld") == [1, 2]
    assert data.has_example("blocksworld") and "b1" in data.example_pddl("blocksworld")
    assert data.problem_nl("blocksworld", 2) == (src / "problems" / "p02.nl").read_text()
    assert data.goal_holds_initially("blocksworld", 1) and not data.goal_holds_initially("blocksworld", 2)


def test_missing_data_names_the_upstream_repository(tmp_path, capsys):
    assert cli_main(["bench", "llmp", "--data", str(tmp_path / "nowhere"), "--scripted", str(tmp_path / "s.json")]) == 2
    err = capsys.readouterr().err
    assert "no LLM+P benchmark data" in err and "github.com/Cranial-XIX/llm-pddl" in err
    assert "f5f897ccabfb" in err and "--data" in err


# ------------------------------------------------------------------------------------ replays

REPLAY = __import__("pathlib").Path(__file__).parent / "replay"


def _replay(tmp, script: str, data, domain: str, problems: str, *extra: str) -> dict[str, dict]:
    out = tmp / f"out-{script}-{'-'.join(extra) or 'default'}"
    assert cli_main(["bench", "llmp", "--data", str(data), "--domains", domain, "--problems", problems,
                     "--repetitions", "1", "--probe", "none", "--scripted", str(REPLAY / f"{script}.json"),
                     "--out", str(out), "--quiet", *extra]) == 0
    recs = {p.stem: json.loads(p.read_text()) for p in (out / "records" / "scripted" / domain).glob("p*.json")}
    recs["_table"] = (out / "table.md").read_text() if (out / "table.md").exists() else ""
    return recs


@pytest.fixture(scope="module")
def replays(tmp_path_factory, llmp_dir):
    """Model-like formulations (tests/bench/replay/*.json) replayed through the CLI: each judged by
    the ground truth. The replies were written from the NL texts, naming objects as a model does."""
    tmp = tmp_path_factory.mktemp("replay")
    return {
        "tyre": _replay(tmp, "tyreworld_unnamed", llmp_dir, "tyreworld", "1"),
        "grip": _replay(tmp, "grippers_left_right", llmp_dir, "grippers", "3"),
        "ask_defaults": _replay(tmp, "ask_first", llmp_dir, "blocksworld", "2"),
        "ask_oracle": _replay(tmp, "ask_first", llmp_dir, "blocksworld", "2", "--user", "oracle"),
        "ask_none": _replay(tmp, "ask_first", llmp_dir, "blocksworld", "2", "--user", "none"),
    }


@pytest.fixture(scope="module")
def rover_replay(tmp_path_factory):
    """A domain outside the seven, in the upstream flat layout (needs no LLM+P data); run with the
    plan-intent check (the default) and with TAPAS_AGENT_INTENT_CHECK=0."""

    tmp = tmp_path_factory.mktemp("replay-rover")
    shutil.copytree(REPLAY / "rovers-lite", tmp / "data" / "rovers-lite")
    on = _replay(tmp, "rovers_singleton", tmp / "data", "rovers-lite", "1-4")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TAPAS_AGENT_INTENT_CHECK", "0")
        off = _replay(tmp, "rovers_singleton", tmp / "data", "rovers-lite", "1-4", "--workers", "1")
    return {"on": on, "off": off}


def test_replay_unnamed_tyreworld_objects_map_by_structure(replays):
    r = replays["tyre"]["p01-r1"]
    assert r["category"] == "ok", r["reason"]
    m = r["mapping"]
    assert m["method"] == "structure"
    assert m["objects"] == {"flat1": "w1", "intact1": "r1", "hub1": "the-hub1", "nut1": "nuts1"}
    assert m["objects_why"]["intact1"].startswith("structure: 5/5") and m["objects_why"]["boot"] == "name"
    assert r["validation"]["valid"] and r["validation"]["strict_domain_pddl_valid"]
    assert "remove-wheel(w1, the-hub1)" in r["mapped_plan"]


def test_replay_grippers_left_right(replays):
    r = replays["grip"]["p03-r1"]
    assert r["category"] == "ok", r["reason"]
    objs = r["mapping"]["objects"]
    used = {k: v for k, v in objs.items() if k.startswith("robot1_")}
    assert used and set(used.values()) <= {"lgripper1", "rgripper1"}  # robot1's own grippers, either way round
    assert len(set(used.values())) == len(used)
    assert r["mapping"]["predicates"]["has_gripper"] == "free(0,1)"  # the only robot-gripper relation


def test_replay_ask_first_then_code_with_each_user(replays):
    for key, by in (("ask_defaults", "defaults"), ("ask_oracle", "oracle")):
        r = replays[key]["p02-r1"]
        assert r["category"] == "ok", (key, r["reason"])
        assert r["asked_user"] and r["user"] == by
        (turn,) = r["user_dialogue"]
        assert turn["stage"] == "initial_state" and turn["by"] == by
        assert [q["id"] for q in turn["questions"]] == ["b2_b3_clear"]
        assert r["llm_by_agent"]["initial_state_generator"]["calls"] == 2  # asked, then wrote the code
        assert "| Blocksworld | 1/1 |" in replays[key]["_table"]  # the report counts problems with questions
    assert replays["ask_defaults"]["p02-r1"]["user_dialogue"][0]["answers"]["b2_b3_clear"].startswith(
        "not stated in the task; use the natural default")
    assert "only b1 is clear" in replays["ask_oracle"]["p02-r1"]["user_dialogue"][0]["answers"]["b2_b3_clear"]
    r = replays["ask_none"]["p02-r1"]
    assert r["category"] == "formulation_error" and "--user none" in r["reason"] and r["asked_user"] is True
    assert r["user_dialogue"][0]["by"] == "unanswered" and r["user_dialogue"][0]["answers"] == {}


def test_replay_outside_domain_with_a_singleton_rover(rover_replay):
    for recs in rover_replay.values():
        for k in ("p01-r1", "p04-r1"):
            r = recs[k]
            assert r["category"] == "ok", r["reason"]
            assert "rover1" in r["mapping"]["dropped"] and "'rover'" in r["mapping"]["dropped"]["rover1"]
            assert all("rover1" not in step for step in r["mapped_plan"])
        assert recs["p04-r1"]["duplicate_of"] == 1 and recs["p01-r1"]["duplicate_of"] is None
        assert recs["p02-r1"]["goal_holds_initially"] and recs["p02-r1"]["plan_length"] == 0
        assert recs["p02-r1"]["success"]
    recs = rover_replay["off"]
    bad = recs["p03-r1"]  # without the check, "back at wp1" stays out of the goal: the ground truth says no
    assert bad["category"] == "invalid_plan" and not bad["success"]
    assert bad["failure"]["unmet_goals"] == ["at(wp1)"]
    assert "| scripted | rovers-lite | p03 | 1 | invalid_plan | unmet goals: at(wp1) |" in recs["_table"]
    assert "| Rovers-lite | ✓ (1/1) | 75 (3/4) |" in recs["_table"]


def test_replay_intent_check_revises_the_goal_and_the_revised_plan_is_judged(rover_replay):
    r = rover_replay["on"]["p03-r1"]
    assert r["category"] == "ok" and r["success"], r["reason"]  # the ground truth judges the revised plan
    ic = r["intent_check"]
    assert (ic["verdict"], ic["rounds"], ic["revisions"], ic["violated"]) == ("revised", 2, 1, [])
    assert ic["violated_by_round"] == [["the rover should be back at wp1"], []] and ic["scores"] == [0.2, 1.0]
    assert ic["steps_by_round"] == [[], []] and ic["unsettled_by_round"] == [[], []]
    assert "navigate(wp2, wp1)" in r["mapped_plan"]  # the revised plan comes home
    assert [s["stage"] for s in r["stages"]] == ["initial_state", "goal", "goal"]
    # the check's own calls: the checker twice and the revision (goal + critic)
    assert r["intent_check_cost"]["calls"] == 4 and r["llm_by_agent"]["intent_checker"]["calls"] == 2
    assert r["without_check"]["llm_calls"] == r["llm_calls"] - 4 == 4
    assert r["without_check"]["excludes"] == "intent_checker calls and the goal revisions they caused"
    for k in ("p01-r1", "p02-r1", "p04-r1"):
        assert rover_replay["on"][k]["intent_check"]["verdict"] == "satisfied"
    table = rover_replay["on"]["_table"]
    assert "| Rovers-lite | ✓ (1/1) | 100 (4/4) |" in table
    assert "| scripted | Rovers-lite | 4 | 4 | 3 / 1 / 0 / 0 | 0 / 0 |" in table  # every init lists assumptions
    assert "| scripted | Rovers-lite | 4 | 5 | " in table and "– (scripted: mechanics only) |" in table


def test_replay_with_the_check_off_records_not_run(rover_replay):
    recs = {k: r for k, r in rover_replay["off"].items() if k.startswith("p")}
    assert len(recs) == 4
    for r in recs.values():
        ic = r["intent_check"]
        assert ic["verdict"] == "not_run" and ic["note"] == "turned off (TAPAS_AGENT_INTENT_CHECK=0)"
        assert "intent_checker" not in r["llm_by_agent"] and r["intent_check_cost"]["calls"] == 0
        assert r["without_check"]["llm_calls"] == r["llm_calls"] == 4
    assert "| scripted | Rovers-lite | 4 | 4 | 0 / 0 / 0 / 4 | 0 / 0 |" in rover_replay["off"]["_table"]
    assert "| scripted | Rovers-lite | 4 | 4 | " in rover_replay["off"]["_table"]


def test_oracle_user_answers_in_words_only_what_was_asked():
    import asyncio

    from tapas_mcp.agents.models import Question
    from tapas_mcp.bench.llmp.user import BenchUser, default_answer
    from tapas_mcp.llm import ScriptedBackend

    backend = ScriptedBackend(['Sure: {"colour_r1": "(robot-has robot1 white)", "extra": "not asked"}'])

    class Services:
        def backend(self, agent):
            assert agent == "user_simulator"
            return backend

    qs = [Question(id="colour_r1", question="Which colour does robot1 start with?"),
          Question(id="height", question="How high is the start cell?", type="integer")]
    answers, info = asyncio.run(BenchUser("oracle").answer(qs, services=Services(), workspace="w1",
                                                           gt_problem="(define (problem x) (:init (robot-has robot1 white)))",
                                                           task_text="Paint the tiles."))
    assert answers == {"colour_r1": "robot-has robot1 white", "height": default_answer()}  # only what was asked
    assert info["by"] == "oracle" and any("PDDL" in n for n in info["notes"])
    req = backend.requests[0]
    assert req.metadata == {"agent": "user_simulator", "workspace": "w1"}
    assert "robot-has robot1 white" in req.messages[1].content and "never write pddl" in req.messages[0].content.lower()
    with pytest.raises(BenchError):
        BenchUser("psychic")


def test_replay_a_revision_that_asks_is_answered_by_the_simulated_user(tmp_path):
    """rovers p03 again; during the goal revision the Goal Generator requests an object and the Initial
    State Generator asks the user: the simulated user answers, the revision continues (the checker is
    not called again for the old plan), and the revised plan is judged."""
    from tapas_mcp.llm import tool_reply

    shutil.copytree(REPLAY / "rovers-lite", tmp_path / "data" / "rovers-lite")
    script = json.loads((REPLAY / "rovers_singleton.json").read_text())
    p03 = script["rovers-lite"]["p03"]
    init = p03["initial_state_generator"]
    ask = tool_reply("ask_user", questions=[{"id": "rock2_where", "question": "Where is the second rock?",
                                              "type": "string"}], why="a second sample was requested")
    request = tool_reply("missing_objects", object_type="Sample", object_description="a second rock sample")
    p03["initial_state_generator"] = [init, ask, init]
    p03["goal_generator"] = [p03["goal_generator"][0], request, p03["goal_generator"][1]]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(script))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(tmp_path / "data"), "--domains", "rovers-lite", "--problems", "3",
                     "--repetitions", "1", "--probe", "none", "--scripted", str(path), "--out", str(out),
                     "--quiet"]) == 0
    r = json.loads((out / "records" / "scripted" / "rovers-lite" / "p03-r1.json").read_text())
    assert r["category"] == "ok", r["reason"]
    assert (r["intent_check"]["verdict"], r["intent_check"]["rounds"], r["intent_check"]["revisions"]) == (
        "revised", 2, 1)
    (turn,) = r["user_dialogue"]
    assert turn["stage"] == "intent_check" and turn["by"] == "defaults" and turn["questions"][0]["id"] == "rock2_where"
    assert r["llm_by_agent"]["intent_checker"]["calls"] == 2 and r["llm_by_agent"]["goal_generator"]["calls"] == 3
    assert [a["tool"] for a in r["adaptations"]] == ["missing_objects"]


def test_replay_an_llm_outage_during_the_revision_is_an_llm_error_record(tmp_path):
    shutil.copytree(REPLAY / "rovers-lite", tmp_path / "data" / "rovers-lite")
    script = json.loads((REPLAY / "rovers_singleton.json").read_text())
    p03 = script["rovers-lite"]["p03"]
    p03["goal_generator"] = [p03["goal_generator"][0], {"raise": "llm_unavailable", "message": "scripted outage"}]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(script))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(tmp_path / "data"), "--domains", "rovers-lite", "--problems", "3",
                     "--repetitions", "1", "--probe", "none", "--scripted", str(path), "--out", str(out),
                     "--quiet", "--no-report"]) == 0
    r = json.loads((out / "records" / "scripted" / "rovers-lite" / "p03-r1.json").read_text())
    assert r["category"] == "llm_error" and "scripted outage" in r["reason"]
    assert r["intent_check"]["verdict"] == "not_run" and "did not finish" in r["intent_check"]["note"]
    assert r["llm_by_agent"]["intent_checker"]["calls"] == 1  # the usage of the failed call is kept


def test_report_judges_the_cost_target_on_real_model_records_only():
    from tapas_mcp.bench.report import render_markdown

    def rec(config, domain, n, calls, tokens, verdict, scripted=False):
        return {"config": config, "domain": domain, "kind": "problem", "problem": n, "repetition": 1,
                "success": True, "category": "ok", "scripted": scripted, "llm_calls": calls, "tokens": tokens,
                "intent_check": {"verdict": verdict}, "assumptions": [{"what": "x"}] if n == 1 else [],
                "memories": {"applied": [{"summary": "m"}], "declined": []},
                "without_check": {"llm_calls": calls - 1, "tokens": tokens - 1000, "excludes": "intent_checker calls only"}}

    records = [rec("real", "blocksworld", 1, 5, 20_000, "satisfied"), rec("real", "blocksworld", 2, 6, 30_000, "revised"),
               rec("real", "blocksworld", 3, 7, 31_000, "satisfied"),
               rec("real", "grippers", 1, 6, 40_000, "violated"), rec("real", "grippers", 2, 6, 20_000, "not_run"),
               rec("real", "grippers", 3, 8, 35_000, "satisfied"),
               {**rec("old", "grippers", 1, 4, 9_000, "satisfied"), "intent_check": None, "without_check": None}]
    md = render_markdown(records)
    assert "| real | Blocksworld | 3 | 6 | 30000 | 5 | 29000 | met |" in md  # medians 6 calls, 30k tokens
    assert "| real | Grippers | 3 | 6 | 35000 | 5 | 34000 | not met |" in md  # 35k tokens > 30k
    assert "| real | Blocksworld | 3 | 1 | 2 / 1 / 0 / 0 | 3 / 0 |" in md
    assert "| real | Grippers | 3 | 1 | 1 / 0 / 1 / 1 | 3 / 0 |" in md
    assert "| old | Grippers | 1 | 1 | 0 / 0 / 0 / 1 | 1 / 0 |" in md  # a record from before the check
    assert "| old | Grippers | 1 | 4 | 9000 | – | – | met |" in md
    assert "minus intent_checker calls only." in md and "Scripted configurations" not in md


def test_an_installed_package_has_no_default_data_folder(monkeypatch, capsys):
    """A wheel install has no checkout beside it: no made-up <venv>/lib/python3.x/shared/... path, but
    an error that says to pass --data (exit 2)."""
    from tapas_mcp import _data
    from tapas_mcp.bench.llmp import cli, dataset
    from tapas_mcp.config import load_settings

    monkeypatch.delenv("TAPAS_LLMP_DATA", raising=False)
    assert dataset.default_data_dir() == (_data.checkout_root().parent / "shared" / "benchmarks" / "llmp").resolve()
    monkeypatch.setattr(_data, "checkout_root", lambda: None)
    assert cli.main(["--write-gt-script", "gt.json"]) == 2
    err = capsys.readouterr().err
    assert "installed package" in err and "--data" in err and "site-packages" not in err
    monkeypatch.setenv("TAPAS_LLMP_DATA", "/somewhere/llmp")  # the setting llmp_data
    assert load_settings().llmp_data == Path("/somewhere/llmp")
    assert dataset.default_data_dir(load_settings().llmp_data) == Path("/somewhere/llmp")
    assert cli.main(["--write-gt-script", "gt.json"]) == 2  # the configured folder is the one read
    assert "/somewhere/llmp does not exist" in capsys.readouterr().err


def test_a_domain_fix_in_one_problem_is_the_version_the_next_problem_starts_from(tmp_path, llmp_dir):
    """Stage 2 on a shared domain (the default): p01's Goal Generator asks for a domain change, the
    Domain Generator makes it, it is applied as version 2 (made by p01), and p02 starts from it."""
    data = Dataset(llmp_dir)
    script = ground_truth_script(data, ["blocksworld"], [1, 2], probe=False)
    gt = script["blocksworld"]["domain_generator"]
    fixed = gt.replace("```python\n", "```python\n# stack only what is held (clarified by p01)\n", 1)
    p01 = script["blocksworld"]["p01"]
    p01["domain_generator"] = fixed
    p01["goal_generator"] = [{"text": "", "tool_calls": [{"name": "action_modification", "arguments": {
        "action_name": "stack", "change_description": "say that only the held block is stacked"}}]}] + [
        p01["goal_generator"]] * 4
    path = tmp_path / "s.json"
    path.write_text(json.dumps(script))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "blocksworld", "--problems", "1-2",
                     "--repetitions", "1", "--probe", "none", "--scripted", str(path), "--out", str(out),
                     "--quiet"]) == 0
    recs = _records(out)
    r1, r2 = recs["p01-r1"], recs["p02-r1"]
    assert r1["category"] == "ok" and r2["category"] == "ok", (r1["reason"], r2["reason"])
    assert r1["upstream_requests"]["applied"] == 1
    assert r1["shared_domain"]["version"] == 1 and r1["shared_domain"]["changes"] == [
        {"version": 2, "status": "accepted", "reason": ""}]
    assert (r2["shared_domain"]["version"], r2["shared_domain"]["made_by"]) == (2, "p01")
    table = (out / "table.md").read_text()
    assert "| scripted | blocksworld | 1 | 1 | stage 1 | 1 | 1 (100 %) | 1 / 0 |" in table
    assert "| scripted | blocksworld | 1 | 2 | p01 | 1 | 1 (100 %) | 0 / 0 |" in table
