"""The Validator: the deterministic goal check against world facts, and the LLM verdict it may
overrule (scripted replies stand in for the LLM: behaviour, not capability)."""

from __future__ import annotations

import pytest

from tapas_mcp.agents.execution import SkillCall, StepRecord, WorldView
from tapas_mcp.agents.validator import (
    ModelPredicate,
    Validator,
    Verdict,
    check_goal,
    ground_atom,
    map_atom,
    parse_validator_reply,
    side_effects,
    world_predicates,
)
from tapas_mcp.llm import LLMUnavailable, ScriptedBackend
from tapas_mcp.ops.replan import world_atom
from tapas_mcp.world.skills import load_definitions
from tests.agents.hanging import cancel_in_flight

pytestmark = pytest.mark.anyio

TABLE = WorldView(world="tabletop", skills=list(load_definitions("tabletop").values()),
                  kinds={"red": "block", "green": "block", "blue": "block", "table": "table"})
KITCHEN = WorldView(world="kitchen", skills=list(load_definitions("kitchen").values()),
                    kinds={"salmon": "item", "pie": "item", "fridge": "container", "microwave": "container",
                           "table": "surface", "counter": "surface"})
TOWER = ["(clear red)", "(handempty)", "(on green blue)", "(on red green)", "(on-table blue)"]
FALLEN = ["(clear red)", "(clear green)", "(clear blue)", "(handempty)", "(on-table blue)", "(on-table green)",
          "(on red green)"]
GOAL = [world_atom(a) for a in ("(on green_block blue_block)", "(on red_block green_block)", "(ontable blue_block)")]


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def log() -> list[StepRecord]:
    return [StepRecord(index=0, instruction="Put green on blue.", step="put_block_onto(green_block, blue_block)",
                       calls=[SkillCall(skill="pick", args={"block": "green"}, success=True),
                              SkillCall(skill="place", args={"block": "green", "on": "blue"}, success=True)],
                       status="done", summary="green is on blue")]


def test_world_predicates_and_atom_mapping():
    preds = world_predicates(TABLE)
    assert {"on", "on-table", "clear", "holding", "handempty"} <= preds
    assert map_atom("(on green-block blue-block)", TABLE, preds) == "(on green blue)"
    assert map_atom("(has-colour red-block red)", TABLE, preds) is None  # no such geometry
    assert map_atom("(on b1 b2)", TABLE, preds) is None  # no such objects


def test_check_goal_holds_and_denies():
    ok = check_goal(TABLE, TOWER, GOAL, normalise=world_atom)
    assert ok.satisfied and ok.complete and [a.world_atom for a in ok.atoms] == [
        "(on green blue)", "(on red green)", "(on-table blue)"]
    bad = check_goal(TABLE, FALLEN, GOAL, normalise=world_atom)
    assert not bad.satisfied and bad.missing == ["(on green blue)"]


def test_check_goal_kitchen_negative_and_unverified():
    atoms = [world_atom(a) for a in ("(on pie kitchentable)", "(heated salmon)")]
    neg = [world_atom("(is_open fridge_305)")]
    facts = ["(on pie table)", "(heated salmon)", "(is_open fridge)", "(handempty)"]
    c = check_goal(KITCHEN, facts, atoms, neg, ["(< (temperature salmon) 60)"], normalise=world_atom)
    assert not c.satisfied and c.missing == ["not (is-open fridge)"]
    assert c.unverified == ["(< (temperature salmon) 60)"]
    c = check_goal(KITCHEN, ["(on pie table)", "(heated salmon)", "(closed fridge)"], atoms, neg, [],
                   normalise=world_atom)
    assert c.satisfied and all(a.holds for a in c.atoms)


async def test_without_llm_the_facts_decide():
    v = Validator()
    assert (await v.review(check_goal(TABLE, TOWER, GOAL, normalise=world_atom), TOWER, log())).verdict == "success"
    r = await v.review(check_goal(TABLE, FALLEN, GOAL, normalise=world_atom), FALLEN, log())
    assert r.verdict == "retry" and "(on green blue)" in r.feedback and r.source == "facts"
    floor = ["(on-floor green)", "(on-table blue)", "(clear blue)", "(handempty)"]
    r = await v.review(check_goal(TABLE, floor, GOAL, normalise=world_atom), floor, log())
    assert r.verdict == "critical" and "green" in r.feedback
    partial = check_goal(TABLE, TOWER, GOAL, unmapped=["(< (total-cost) 5)"], normalise=world_atom)
    r = await v.review(partial, TOWER, log())
    assert r.verdict == "success" and r.unverified == ["(< (total-cost) 5)"]


UNSEEN = "(has-colour red-block red)"  # the tabletop has no geometry for colours


async def test_the_llm_is_not_asked_when_the_world_observes_every_goal_atom():
    llm = ScriptedBackend([])  # a call would raise
    for facts in (TOWER, FALLEN):
        r = await Validator(llm).review(check_goal(TABLE, facts, GOAL, normalise=world_atom), facts, log())
        assert r.source == "facts" and r.llm_verdict is None
    assert llm.calls == 0


async def test_llm_success_is_overruled_when_facts_deny_a_goal_atom():
    llm = ScriptedBackend(['{"verdict": "success", "feedback": "the log shows every step done"}'])
    check = check_goal(TABLE, FALLEN, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    r = await Validator(llm).review(check, FALLEN, log())
    assert r.verdict == "retry" and r.overruled and r.llm_verdict == "success"
    assert "(on green blue)" in r.feedback
    req = llm.requests[0]
    assert req.agent == "validator" and req.response_format == "json"
    text = req.messages[1].content
    assert "DOES NOT HOLD" in text and "put_block_onto(green_block, blue_block)" in text and "(on red green)" in text
    assert "(has-colour red-block red)" in text and "Task:" not in text  # no task: its section is left out


async def test_the_validators_user_message_is_its_prompt_file(edit_prompt):
    edit_prompt("validator.user", "Judge {{TASK}}.\n\nUnchecked: {{UNVERIFIED}}.")
    llm = ScriptedBackend(['{"verdict": "retry"}'] * 2)
    check = check_goal(TABLE, FALLEN, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    for task in ("the tower", None):
        await Validator(llm).review(check, FALLEN, log(), task=task)
    unchecked = f"Unchecked: {', '.join(check.unverified)}."
    assert [r.messages[1].content for r in llm.requests] == [f"Judge the tower.\n\n{unchecked}", unchecked]


async def test_llm_verdicts_on_what_the_world_cannot_observe():
    partial = check_goal(TABLE, TOWER, GOAL, unmapped=["(< (total-cost) 5)"], normalise=world_atom)
    r = await Validator(ScriptedBackend(['{"verdict": "critical", "feedback": "the arm is damaged"}'])).review(
        partial, TOWER, log())
    assert r.verdict == "critical" and r.feedback == "the arm is damaged"
    r = await Validator(ScriptedBackend(
        ['```json\n{"verdict": "success", "feedback": "", "unverified": {"(< (total-cost) 5)": true}}\n```'])).review(
        partial, TOWER, log())
    assert r.verdict == "success" and r.unverified == [] and r.llm_judged == {"(< (total-cost) 5)": True}
    assert r.source == "llm" and not r.overruled
    r = await Validator(ScriptedBackend(
        ['{"verdict": "success", "unverified": {"(< (total-cost) 5)": false}}'])).review(partial, TOWER, log())
    assert r.verdict == "retry" and r.unverified == ["(< (total-cost) 5)"]
    r = await Validator(ScriptedBackend(['{"verdict": "success", "feedback": "looks done"}'])).review(
        partial, TOWER, log())  # success without judging the unobservable goal: it stays unverified
    assert r.verdict == "success" and r.unverified == ["(< (total-cost) 5)"]


async def test_bad_or_failed_llm_leaves_the_facts_in_charge():
    bad = check_goal(TABLE, FALLEN, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    r = await Validator(ScriptedBackend(["looks fine to me"])).review(bad, FALLEN, log())
    assert r.verdict == "retry" and "not the expected JSON" in r.feedback
    r = await Validator(ScriptedBackend([LLMUnavailable("down")])).review(bad, FALLEN, log())
    assert r.verdict == "retry" and "LLM failed" in r.feedback


async def test_the_validator_asks_once_with_its_metadata():
    llm = ScriptedBackend(['{"verdict": "retry", "feedback": "restack"}'])
    check = check_goal(TABLE, FALLEN, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    r = await Validator(llm, max_tokens=55, workspace="ws3").review(check, FALLEN, log(), task="stack them")
    assert r.verdict == "retry" and r.llm_verdict == "retry" and llm.calls == 1
    req = llm.requests[0]
    assert req.metadata == {"agent": "validator", "workspace": "ws3"} and req.max_tokens == 55
    assert req.tools == [] and req.tool_choice is None and [m.role for m in req.messages] == ["system", "user"]
    assert req.messages[1].content.startswith("Task: stack them")


async def test_cancelling_a_review_cancels_the_llm_call_in_flight():
    check = check_goal(TABLE, FALLEN, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    assert await cancel_in_flight(lambda backend: Validator(backend).review(check, FALLEN, log())) == ["validator"]


# ------------------------------------------------------------------------------ goals in world terms

KITCHEN_MODEL = {"on-surface": ModelPredicate(name="on_surface", types=["food", "surface"]),
                 "door-open": ModelPredicate(name="door_open", types=["container"]),
                 "is-heated": ModelPredicate(name="is_heated", types=["food"])}


@pytest.mark.parametrize("goal,world", [
    ("(on_surface pie kitchen_table)", "(on pie table)"),
    ("(onSurface salmon kitchen_table)", "(on salmon table)"),
    ("(door_open fridge)", "(is-open fridge)"),
    ("(is_heated salmon)", "(heated salmon)"),
    ("(appliance_on microwave)", "(is-on microwave)"),
    ("(inside pie fridge)", "(inside pie fridge)"),
    ("(agent_at fridge)", "(near fridge)"),
    ("(on microwave)", "(is-on microwave)"),  # the kitchen's on takes an item and a surface: this is is_on
    ("(on_table pie)", "(on pie table)"),  # objects named in the predicate go where their kinds fit
    ("(microwave_on)", "(is-on microwave)"),
    ("(pie_in_fridge)", "(inside pie fridge)"),
    ("(fridge_closed)", "(closed fridge)"),
])
def test_goal_predicates_map_by_name_tokens_and_argument_kinds(goal, world):
    model = ModelPredicate(name=goal.strip("()").split()[0])  # its own spelling (world_atom lower-cases it)
    w, how = ground_atom(world_atom(goal), KITCHEN, world_predicates(KITCHEN), model)
    assert w is not None and world_atom(w) == world, how


@pytest.mark.parametrize("goal,why", [
    ("(on_surface fridge kitchen_table)", "no predicate"),  # a fridge is no item: the kinds do not fit
    ("(is_delicious pie)", "no predicate"),
    ("(on_surface pie moon)", "no world object for moon"),
])
def test_goal_atoms_without_a_world_counterpart_are_not_mapped(goal, why):
    w, how = ground_atom(world_atom(goal), KITCHEN, world_predicates(KITCHEN))
    assert w is None and why in how


def test_tabletop_on_table_is_the_worlds_on_table():
    assert map_atom("(on blue table)", TABLE, world_predicates(TABLE)) == "(on-table blue)"
    # objects in the name keep their order: red_on_blue is (on red blue), never (on blue red)
    w, _ = ground_atom("(red-on-blue)", TABLE, world_predicates(TABLE), ModelPredicate(name="red_on_blue"))
    assert w == "(on red blue)"


def test_kitchen_goals_checked_from_geometry_and_the_unobservable_reported():
    facts = ["(on pie table)", "(on salmon table)", "(heated salmon)", "(is_open fridge)", "(handempty)"]
    atoms = [world_atom(a) for a in ("(on_surface pie kitchen_table)", "(on_surface salmon kitchen_table)",
                                     "(is_heated salmon)", "(is_delicious pie)")]
    c = check_goal(KITCHEN, facts, atoms, [world_atom("(door_open fridge)")], normalise=world_atom,
                   predicates=KITCHEN_MODEL)
    by = {a.goal: a for a in c.atoms}
    assert by["(on-surface pie kitchen-table)"].world_atom == "(on pie table)"
    assert by["(on-surface pie kitchen-table)"].judged_by == "geometry" and by["(on-surface pie kitchen-table)"].holds
    assert by["(heated salmon)"].holds and by["(not (door-open fridge))"].holds is False
    assert by["(is-delicious pie)"].judged_by == "unverified" and by["(is-delicious pie)"].holds is None
    assert c.missing == ["not (is-open fridge)"] and c.unverified == ["(is-delicious pie)"]


def test_the_llm_judgement_is_recorded_per_atom():
    check = check_goal(TABLE, TOWER, GOAL + [world_atom(UNSEEN)], normalise=world_atom)
    v = Verdict(verdict="success", llm_judged={world_atom(UNSEEN): True})
    judged = check.judged(v)
    by = {a.goal: a for a in judged.atoms}
    assert by[world_atom(UNSEEN)].judged_by == "llm" and by[world_atom(UNSEEN)].holds is True
    assert judged.unverified == [] and judged.observed
    only_unseen = check_goal(TABLE, TOWER, [world_atom(UNSEEN)], normalise=world_atom).judged(v)
    assert not only_unseen.observed  # nothing the world saw: execute_plan reports partial, not success


def test_parse_validator_reply():
    assert parse_validator_reply('{"verdict": "retry", "feedback": "x"}')["verdict"] == "retry"
    assert parse_validator_reply('{"verdict": "maybe"}') is None
    assert parse_validator_reply("no json") is None


def test_side_effects_are_the_changes_the_goal_did_not_ask_for():
    start = ["(closed fridge)", "(closed microwave)", "(inside pie fridge)", "(inside salmon fridge)", "(handempty)"]
    end = ["(is_open fridge)", "(closed microwave)", "(is_on microwave)", "(on pie table)", "(heated pie)",
           "(holding salmon)", "(near table)"]
    check = check_goal(KITCHEN, end, [world_atom("(on_surface pie kitchen_table)")], normalise=world_atom,
                       predicates=KITCHEN_MODEL)
    changes = side_effects(start, end, check, normalise=world_atom,
                           start_positions={"pie": [0, 0, 0], "salmon": [0, 0, 0], "cup": [1, 1, 0]},
                           end_positions={"pie": [2, 0, 0], "salmon": [0.5, 0, 0], "cup": [1, 1.2, 0]})
    got = {(c.kind, c.fact or c.object) for c in changes}
    assert got == {("door_open", "(is_open fridge)"), ("appliance_on", "(is_on microwave)"),
                   ("heated", "(heated pie)"), ("holding", "(holding salmon)"),
                   ("moved", "(inside salmon fridge)"), ("moved", "cup")}, got
    # the pie's old place, the fridge's closed state, the hand, the agent's place: implied, not reported
    assert not any(c.object == "pie" and c.kind == "moved" for c in changes)
    assert side_effects(start, start, check, normalise=world_atom) == []


def test_side_effects_match_names_in_any_spelling():
    view = WorldView(world="tabletop", skills=TABLE.skills,
                     kinds={"red_block": "block", "blue_block": "block", "table": "table"})
    end = ["(on red_block blue_block)", "(on-table blue_block)", "(clear red_block)", "(handempty)"]
    check = check_goal(view, end, [world_atom("(on red_block blue_block)")], normalise=world_atom)
    start = ["(on-table red_block)", "(on-table blue_block)", "(clear red_block)", "(clear blue_block)", "(handempty)"]
    assert side_effects(start, end, check, normalise=world_atom, start_positions={"red_block": [0, 0, 0]},
                        end_positions={"red_block": [0, 0.2, 0.06]}) == []
    moved = side_effects(start, start, check, normalise=world_atom, start_positions={"blue_block": [0, 0, 0]},
                         end_positions={"blue_block": [0.1, 0, 0]})
    assert [(c.kind, c.object) for c in moved] == [("moved", "blue_block")]


# ---- a predicate no name maps, grounded by extension (the model's initial state vs the world's reset state)
ITEM_AT = ModelPredicate(name="item_at", types=["item", "place"], initial=[["salmon", "fridge"], ["pie", "fridge"]],
                         domain=[["salmon", "pie"], ["fridge", "microwave", "kitchen_table", "counter"]])
RESET = ["(closed fridge)", "(closed microwave)", "(inside salmon fridge)", "(inside pie fridge)", "(handempty)",
         "(near table)"]
SERVED = ["(is_open fridge)", "(on pie table)", "(inside salmon microwave)", "(handempty)"]


def test_a_goal_predicate_no_name_maps_is_grounded_by_extension():
    goal = [world_atom("(item_at pie kitchen_table)"), world_atom("(item_at salmon microwave)")]
    preds = {"item-at": ITEM_AT}
    check = check_goal(KITCHEN, SERVED, goal, normalise=world_atom, predicates=preds, reset_facts=RESET)
    assert [a.world_atom for a in check.atoms] == ["(on pie table)", "(inside salmon microwave)"]
    assert all(a.judged_by == "geometry" and a.holds for a in check.atoms) and check.complete
    assert "by extension: 2/2 initial facts agree" in check.atoms[0].mapping
    # without the reset state the names decide, as before: the kitchen has no predicate for item_at
    before = check_goal(KITCHEN, SERVED, goal, normalise=world_atom, predicates=preds)
    assert all(a.judged_by == "unverified" for a in before.atoms)
    assert "no predicate for item_at" in before.atoms[0].mapping


def test_disagreement_or_ambiguity_leaves_the_atom_unverified_with_the_reason():
    goal = [world_atom("(item_at pie kitchen_table)")]
    wrong = ITEM_AT.model_copy(update={"initial": [["salmon", "fridge"], ["pie", "counter"]]})
    check = check_goal(KITCHEN, SERVED, goal, normalise=world_atom, predicates={"item-at": wrong}, reset_facts=RESET)
    assert check.atoms[0].judged_by == "unverified" and "no world predicate agrees" in check.atoms[0].mapping
    # marked(fridge) at the start: the fridge is closed and the agent is near it: either, so neither
    marked = ModelPredicate(name="marked", types=["place"], initial=[["fridge"]], domain=[["fridge"]])
    check = check_goal(KITCHEN, SERVED, [world_atom("(marked fridge)")], normalise=world_atom,
                       predicates={"marked": marked}, reset_facts=["(closed fridge)", "(near fridge)"])
    assert check.atoms[0].world_atom is None and "ambiguous" in check.atoms[0].mapping
    # two model objects that are one world object: no correspondence
    twice = ITEM_AT.model_copy(update={"domain": [["salmon", "pie"], ["fridge", "table", "kitchen_table"]]})
    check = check_goal(KITCHEN, SERVED, goal, normalise=world_atom, predicates={"item-at": twice}, reset_facts=RESET)
    assert check.atoms[0].world_atom is None and "both the world's table" in check.atoms[0].mapping


def test_a_goal_object_outside_every_member_is_not_mapped():
    goal = [world_atom("(item_at pie salmon)")]  # an item where a place must be
    check = check_goal(KITCHEN, SERVED, goal, normalise=world_atom, predicates={"item-at": ITEM_AT}, reset_facts=RESET)
    assert check.atoms[0].world_atom is None and "fit none of its members" in check.atoms[0].mapping
