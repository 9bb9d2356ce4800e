"""bench adapt: data consistency, the ground-truth checker, and the runner's mechanics (scripted LLM).

The scripted replies stand in for an LLM and only exercise the mechanics: an agent that asks gets
the withheld facts from the simulated user; one that writes a value without asking is counted as
'assumed instead of asked'. No figure here is a capability claim.
"""

from __future__ import annotations

import json

import pytest

from tapas_mcp.bench import adapt
from tapas_mcp.config import load_settings
from tapas_mcp.llm import tool_reply
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.results import PlanStep

SETS = adapt.load_sets()
BY_NAME = {s.name: s for s in SETS}


def _steps(*texts: str) -> list[PlanStep]:
    out = []
    for i, t in enumerate(texts):
        name, rest = t.split("(", 1)
        out.append(PlanStep(index=i, action=name, args=[a.strip() for a in rest.rstrip(")").split(",") if a.strip()]))
    return out


def _gt(set_name: str, pid: str) -> adapt.GroundTruth:
    s = BY_NAME[set_name]
    return adapt.GroundTruth.load(s, next(p for p in s.problems if p.id == pid))


def test_data_has_four_sets_of_five_with_withheld_facts():
    assert [s.name for s in SETS] == list(adapt.SET_ORDER)
    assert all(len(s.problems) == 5 for s in SETS)
    for s in SETS:
        assert s.paper_success_pct == adapt.PAPER_TABLE_III[s.name]
        for p in s.problems:
            assert p.facts, (s.name, p.id)
            for f in p.facts:  # the withheld value is in the ground truth, not in the text the agents get
                assert adapt.probe_fact(s.problem_pddl(p), f) is True, (s.name, p.id, f.id)
                if s.name.endswith("battery"):
                    assert str(f.value) not in p.initial_state_nl.split()


def test_all_20_ground_truth_problems_are_solvable_and_valid(capsys):
    assert adapt.check_data(SETS) == 0
    assert "20 of 20 ground-truth problems solved and validated" in capsys.readouterr().out


def test_gt_checker_rejects_battery_violation_and_accepts_valid_plan():
    gt = _gt("grippers_battery", "p01")  # battery 30, move costs 10, keep >= 20: exactly one move
    good = _steps("pick(robot1, ball1, room1, left1)", "pick(robot1, ball2, room1, right1)", "move(robot1, room1, room2)",
                  "drop(robot1, ball1, room2, left1)", "drop(robot1, ball2, room2, right1)")
    assert gt.check(good).valid
    wasteful = _steps("pick(robot1, ball1, room1, left1)", "move(robot1, room1, room2)", "drop(robot1, ball1, room2, left1)",
                      "move(robot1, room2, room1)", "pick(robot1, ball2, room1, right1)", "move(robot1, room1, room2)",
                      "drop(robot1, ball2, room2, right1)")
    bad = gt.check(wasteful)
    assert not bad.valid and bad.category == "invalid_plan" and "battery" in bad.reason
    # floortile: one paint too many for the battery is rejected too
    ft = _gt("floortile_battery", "p04")  # 12 units, move 3, paint 1, keep >= 7
    ok = _steps("paint-up(robot1, tile_2-1, tile_1-1, white)", "move-right(robot1, tile_1-1, tile_1-2)",
                "change-color(robot1, white, black)", "paint-down(robot1, tile_0-2, tile_1-2, black)")
    assert ft.check(ok).valid
    detour = _steps("paint-up(robot1, tile_2-1, tile_1-1, white)", "move-down(robot1, tile_1-1, tile_0-1)",
                    "move-right(robot1, tile_0-1, tile_0-2)", "move-up(robot1, tile_0-2, tile_1-2)",
                    "change-color(robot1, white, black)", "paint-down(robot1, tile_0-2, tile_1-2, black)")
    assert not ft.check(detour).valid


def test_gt_mapping_normalises_names_and_fits_argument_order():
    gt = _gt("grippers_battery", "p01")
    # a generated model's own names: pick_up / Move, gripper before ball, capitalised objects
    steps = _steps("pick_up(robot1, left1, ball1, room1)", "pick_up(robot1, right1, ball2, room1)", "Move(Robot1, room1, room2)",
                   "release(robot1, ball1, room2, left1)", "release(robot1, ball2, room2, right1)")
    chk = gt.check(steps)
    assert chk.valid, chk
    assert chk.mapped_plan[0] == "pick(robot1, ball1, room1, left1)"
    unmappable = gt.check(_steps("teleport(robot1, room2)"))
    assert unmappable.category == "unmappable" and "teleport" in unmappable.reason
    # the shared schema-level renaming (bench.mapping): an object the ground truth lacks is unmappable
    bw = _gt("bw_colour", "p01")
    assert bw.check(_steps("unstack(b2, b1)", "put_down(b2)", "pick_up(b3)", "stack(b3, b1)")).valid
    extra = bw.check(_steps("unstack(arm, b2, b1)", "put_down(arm, b2)", "pick_up(arm, b3)", "stack(arm, b3, b1)"))
    assert extra.category == "unmappable" and "arm" in extra.reason
    # one renaming for the whole plan: swapping stack's arguments in one step only cannot be "fixed" by the mapping
    bw3 = _gt("bw_colour", "p03")  # red b3 on white b1, black b2 on red b3
    assert bw3.check(_steps("pickup(b3)", "stack(b1, b3)", "pickup(b2)", "stack(b3, b2)")).valid  # swapped throughout
    assert not bw3.check(_steps("pickup(b3)", "stack(b3, b1)", "pickup(b2)", "stack(b3, b2)")).valid  # mixed orders


def test_simulated_user_answers_specific_and_group_questions():
    s = BY_NAME["bw_colour"]
    from tapas_mcp.agents.models import Question

    user = adapt.SimulatedUser(s.problems[0].facts)
    a = user.answer([Question(id="color_b1", question="What colour is block b1?"),
                     Question(id="colours", question="What are the colours of the blocks?"),
                     Question(id="weight_b2", question="How heavy is b2?", type="number")])
    assert a["color_b1"] == "red" and "b3: blue" in a["colours"] and a["weight_b2"] == "unknown"
    assert all(user.facts_asked().values()) and user.unmatched == ["weight_b2"]


# ------------------------------------------------------------------------------------ scripted runs

GRIPPERS_BASE = """\
from unified_planning.shortcuts import *
Robot = UserType("Robot")
Room = UserType("Room")
Ball = UserType("Ball")
Gripper = UserType("Gripper")
at_robby = Fluent("at_robby", BoolType(), r=Robot, room=Room)
at = Fluent("at", BoolType(), b=Ball, room=Room)
free = Fluent("free", BoolType(), r=Robot, g=Gripper)
carry = Fluent("carry", BoolType(), r=Robot, b=Ball, g=Gripper)
#BATTERY_FLUENT
move = InstantaneousAction("move", r=Robot, frm=Room, to=Room)
r, frm, to = move.parameters
move.add_precondition(at_robby(r, frm))
move.add_precondition(Not(Equals(frm, to)))
move.add_effect(at_robby(r, frm), False)
move.add_effect(at_robby(r, to), True)
#BATTERY_MOVE
pick = InstantaneousAction("pick", r=Robot, b=Ball, room=Room, g=Gripper)
r, b, room, g = pick.parameters
pick.add_precondition(at(b, room))
pick.add_precondition(at_robby(r, room))
pick.add_precondition(free(r, g))
pick.add_effect(carry(r, b, g), True)
pick.add_effect(at(b, room), False)
pick.add_effect(free(r, g), False)
drop = InstantaneousAction("drop", r=Robot, b=Ball, room=Room, g=Gripper)
r, b, room, g = drop.parameters
drop.add_precondition(carry(r, b, g))
drop.add_precondition(at_robby(r, room))
drop.add_effect(at(b, room), True)
drop.add_effect(free(r, g), True)
drop.add_effect(carry(r, b, g), False)
problem = Problem("grippers")
for f in (at_robby, at, free, carry):
    problem.add_fluent(f, default_initial_value=False)
#BATTERY_ADD
problem.add_actions([move, pick, drop])
"""
GRIPPERS_BATTERY = (GRIPPERS_BASE.replace("#BATTERY_FLUENT", 'battery = Fluent("battery", IntType(0, 100), r=Robot)')
                    .replace("#BATTERY_MOVE", "move.add_precondition(GE(battery(r), 10))\nmove.add_decrease_effect(battery(r), 10)")
                    .replace("#BATTERY_ADD", "problem.add_fluent(battery)"))
INIT = """\
robot1 = Object("robot1", Robot)
room1 = Object("room1", Room)
room2 = Object("room2", Room)
ball1 = Object("ball1", Ball)
ball2 = Object("ball2", Ball)
left1 = Object("left1", Gripper)
right1 = Object("right1", Gripper)
problem.add_objects([robot1, room1, room2, ball1, ball2, left1, right1])
problem.set_initial_value(at_robby(robot1, room1), True)
problem.set_initial_value(at(ball1, room1), True)
problem.set_initial_value(at(ball2, room1), True)
problem.set_initial_value(free(robot1, left1), True)
problem.set_initial_value(free(robot1, right1), True)
"""
GOAL = ("problem.add_goal(at(ball1, room2))\nproblem.add_goal(at(ball2, room2))\n"
        "problem.add_goal(GE(battery(robot1), 20))\n")


def ok(score: float = 0.9) -> str:
    return json.dumps({"score": score, "feedback": "ok"})


def py(code: str) -> str:
    return f"Here is the code.\n```python\n{code}```\n"


def _book(asks: bool):
    from tapas_mcp.bench.common import ScriptBook

    return ScriptBook({"grippers_battery": {"p01": _script(asks)}})


def _script(asks: bool) -> dict[str, list]:
    """Domain and init without battery; the Goal Generator requests the fluent; the domain gains it;
    the Initial State Generator then asks for the level (or, when not ``asks``, writes 100)."""
    bat_fluent = tool_reply("missing_or_incorrect_fluent", fluent_name="battery",
                            fluent_description="battery level per robot; each move costs 10 units")
    init_battery = INIT + "problem.set_initial_value(battery(robot1), {level})\n"
    if asks:
        init_replies = [py(INIT), tool_reply("ask_user", questions=[
            {"id": "battery_robot1", "question": "What is robot1's current battery level?", "type": "integer"}]),
            py(init_battery.format(level=30))]
        critic = [ok()] * 5
    else:
        init_replies = [py(INIT), py(init_battery.format(level=100))]
        critic = [ok()] * 5
    return {"domain_generator": [py(GRIPPERS_BASE.replace("#BATTERY_FLUENT", "").replace("#BATTERY_MOVE", "")
                                    .replace("#BATTERY_ADD", "")), py(GRIPPERS_BATTERY)],
            "initial_state_generator": init_replies,
            "goal_generator": [bat_fluent, py(GOAL)],
            "critic": critic}


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.mark.anyio
async def test_scripted_agent_that_assumes_is_counted(rt):
    s = BY_NAME["grippers_battery"]
    ws, _ = rt.store.ensure(None)
    svc = adapt._scripted_services(_book(asks=False), {ws.id: ("grippers_battery", "p01")})
    rec = await adapt.run_problem(rt, svc, s, s.problems[0], workspace=ws.id)
    assert rec["status"] == "solved" and rec["questions"] == []
    assert rec["assumed"] is True and rec["assumed_facts"] == ["battery_robot1"]
    assert rec["assumed_value_matches"] == {"battery_robot1": False}  # wrote 100, the user's robot has 30
    # with 100 units the planner has no reason to save moves; the ground truth (30 units) judges the plan
    chk = _gt("grippers_battery", "p01").check(_steps(*rec["plan"]))
    assert rec["success"] is chk.valid and rec["category"] == chk.category
    if not chk.valid:  # what ENHSP returns here: a 3-move plan, 0 units left < 20
        assert "battery" in rec["reason"]
    # this script has no intent-checker reply: the check fails, the record says so and goes on
    assert rec["intent_check"]["verdict"] == "not_run" and "the intent checker failed" in rec["intent_check"]["note"]


def test_cli_scripted_run_asks_gets_answers_and_reports(tmp_path, capsys):
    script = adapt.DATA_DIR / "smoke_script.json"  # the shipped smoke script is the asking scenario
    assert json.loads(script.read_text())["grippers_battery"]["p01"] == _script(asks=True)
    out = tmp_path / "out"
    rc = adapt.main(["--sets", "grippers_battery", "--problems", "1", "--scripted", str(script), "--out", str(out),
                     "--home", str(tmp_path / "home")])
    assert rc == 0
    recs = [json.loads(p.read_text()) for p in sorted((out / "records").rglob("*.json"))]
    assert len(recs) == 1
    r = recs[0]
    assert r["rounds"] == 1 and [q["id"] for q in r["questions"]] == ["battery_robot1"]
    assert r["facts_asked"] == {"battery_robot1": True} and r["assumed"] is False
    assert r["success"] is True and r["category"] == "valid", r
    assert any(a["decision"] == "applied" and a["tool"] == "missing_or_incorrect_fluent" for a in r["adaptations"])
    # issue 14: the formulation's assumptions, plan_task's intent check and the memories are on record
    ic = r["intent_check"]
    assert (ic["verdict"], ic["rounds"], ic["revisions"], ic["violated"]) == ("satisfied", 1, 0, []), ic
    assert r["llm_by_agent"]["intent_checker"]["calls"] == 1
    assert r["intent_check_cost"] == {"calls": 1, "tokens": r["llm_by_agent"]["intent_checker"]["tokens"]}
    assert r["without_check"] == {"llm_calls": r["llm_calls"] - 1,
                                  "tokens": r["tokens"] - r["llm_by_agent"]["intent_checker"]["tokens"],
                                  "excludes": "intent_checker calls and the goal revisions they caused"}
    assert r["assumptions"] and {a["part"] for a in r["assumptions"]} <= {"domain", "initial_state", "goal"}
    assert any(a["kind"] == "closed_world" and a["part"] == "initial_state" for a in r["assumptions"])
    assert r["memories"] == {"applied": [], "declined": []}
    md = (out / "report.md").read_text()
    assert "| scripted | Grippers | 1 | 1 | 1 / 0 / 0 / 0 | 0 / 0 |" in md, md
    assert "Scripted backend" in md and "| 100% |" in md and "arXiv:2506.19592" in md and "shared/" not in md
    table = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(table) >= 3 and len({ln.count("|") for ln in table}) == 1  # header, rule and rows agree
    summary = json.loads((out / "results.json").read_text())["summary"][0]
    assert summary["success"] == 1 and summary["assumed"] == 0 and summary["paper_pct"] == 100.0
    # resumable: a second run skips the finished record
    assert adapt.main(["--sets", "grippers_battery", "--problems", "1", "--scripted", str(script), "--out", str(out),
                       "--home", str(tmp_path / "home")]) == 0
    assert len(list((out / "records").rglob("*.json"))) == 1
    assert "(cached)" in capsys.readouterr().err


def test_default_output_is_not_the_current_folder(tmp_path, monkeypatch, capsys):
    import tempfile

    script = adapt.DATA_DIR / "smoke_script.json"
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    (tmp_path / "tmp").mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    assert adapt.main(["--sets", "grippers_battery", "--problems", "1", "--scripted", str(script)]) == 0
    assert list(cwd.iterdir()) == []
    (out,) = (tmp_path / "tmp").glob("tapas-bench-adapt-*")
    assert (out / "report.md").is_file() and str(out) in capsys.readouterr().err


def test_bad_options_are_clear_errors(tmp_path, capsys):
    assert adapt.main(["--sets", "nope"]) == 2
    assert "unknown adapt set" in capsys.readouterr().err
    bad = tmp_path / "s.json"
    bad.write_text("[1, 2]")
    assert adapt.main(["--scripted", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "bench script is a JSON object" in capsys.readouterr().err
    assert adapt.main(["--sets", "bw_colour", "--problems", "9"]) == 2
    assert "has no problem p09" in capsys.readouterr().err


@pytest.mark.anyio
async def test_elicit_mode_answers_inside_the_call(rt):
    s = BY_NAME["grippers_battery"]
    ws, _ = rt.store.ensure(None)
    svc = adapt._scripted_services(_book(asks=True), {ws.id: ("grippers_battery", "p01")})
    rec = await adapt.run_problem(rt, svc, s, s.problems[0], workspace=ws.id, answer_mode="elicit")
    assert rec["rounds"] == 0 and rec["facts_asked"] == {"battery_robot1": True} and not rec["assumed"]
    assert rec["success"] is True, rec


def test_no_llm_configured_is_a_clear_error(tmp_path, capsys, monkeypatch):
    import os

    for k in list(os.environ):
        if k.startswith("TAPAS_LLM_"):
            monkeypatch.delenv(k)
    monkeypatch.setenv("TAPAS_CONFIG", str(tmp_path / "none.toml"))
    assert adapt.main(["--sets", "bw_colour", "--problems", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no LLM is configured" in err and "--scripted" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.anyio
async def test_record_timeout_and_llm_errors_become_records(rt):
    import anyio

    from tapas_mcp.bench.common import ScriptBook
    from tapas_mcp.llm import ScriptedBackend
    from tapas_mcp.ops.runtime import LLMServices

    async def slow(request):
        await anyio.sleep(30)
        return "never"

    s = BY_NAME["floortile_battery"]
    rec = await adapt.run_problem(rt, LLMServices(lambda a: ScriptedBackend(slow), env={}), s, s.problems[0],
                                  record_timeout_s=0.5)
    assert rec["category"] == "timeout" and rec["success"] is False and rec["assumed"] is False
    ws, _ = rt.store.ensure(None)
    book = ScriptBook({"*": {"domain_generator": {"raise": "llm_unavailable", "message": "provider down"}}})
    rec = await adapt.run_problem(rt, adapt._scripted_services(book, {}), s, s.problems[0], workspace=ws.id)
    assert rec["category"] == "llm_error" and "provider down" in rec["reason"]


@pytest.mark.anyio
async def test_records_carry_memories_applied_and_declined_and_the_check_off_says_not_run(tmp_path):
    """A fresh home with two memories: the scripted judge applies the battery one and declines the
    other with a reason; the record lists both and the report counts them. The check is off here."""
    import dataclasses

    from tapas_mcp.bench.common import ScriptBook
    from tapas_mcp.memory import MemoryStore

    runtime = Runtime.open(load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1))
    try:
        store = MemoryStore(runtime.settings)
        keep = store.store("When a robot runs on a battery, keep at least 20 units of charge when the task ends.")
        skip = store.store("When a robot carries balls between rooms, count the balls in each room at the end.")
        decisions = {"decisions": [{"id": keep, "accept": True, "reason": "the task has a battery"},
                                   {"id": skip, "accept": False, "reason": "no counting is asked for"}]}
        script = {"grippers_battery": {"p01": _script(asks=False)}, "*": {"memory_judge": json.dumps(decisions)}}
        s = BY_NAME["grippers_battery"]
        ws, _ = runtime.store.ensure(None)
        svc = adapt._scripted_services(ScriptBook(script), {ws.id: ("grippers_battery", "p01")})
        svc.options = dataclasses.replace(svc.options, intent_check=False)
        rec = await adapt.run_problem(runtime, svc, s, s.problems[0], workspace=ws.id)
    finally:
        runtime.close()
    assert rec["status"] == "solved", rec
    assert rec["intent_check"] == {"verdict": "not_run", "rounds": 0, "revisions": 0, "violated": [],
                                   "note": "turned off (TAPAS_AGENT_INTENT_CHECK=0)", "scores": []}
    assert "intent_checker" not in rec["llm_by_agent"] and rec["without_check"]["llm_calls"] == rec["llm_calls"]
    assert rec["intent_check_cost"] == {"calls": 0, "tokens": 0}
    applied, declined = rec["memories"]["applied"], rec["memories"]["declined"]
    assert applied and {m["reason"] for m in applied} == {"the task has a battery"}
    assert declined and {m["reason"] for m in declined} == {"no counting is asked for"}
    assert all("battery" in m["summary"] for m in applied) and all("count" in m["summary"] for m in declined)
    row = adapt.summarise([dict(rec, config="scripted")], [s])[0]
    assert row["intent"] == {"satisfied": 0, "revised": 0, "violated": 0, "not_run": 1}
    assert (row["memories_applied"], row["memories_declined"]) == (len(applied), len(declined))
    md = adapt.render_markdown([row], {"scripted": True})
    assert f"| 0 / 0 / 0 / 1 | {len(applied)} / {len(declined)} |" in md
