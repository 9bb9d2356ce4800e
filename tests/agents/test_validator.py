"""The Validator: the deterministic goal check against world facts, and the LLM verdict it may
overrule (scripted replies stand in for the LLM: behaviour, not capability)."""

from __future__ import annotations

import pytest

from tapas_mcp.agents.executor import SkillCall, StepRecord, WorldView
from tapas_mcp.agents.validator import (
    Validator,
    check_goal,
    map_atom,
    parse_validator_reply,
    world_predicates,
)
from tapas_mcp.llm import LLMUnavailable, ScriptedBackend
from tapas_mcp.ops.replan import world_atom
from tapas_mcp.world.skills import load_definitions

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


async def test_llm_success_is_overruled_when_facts_deny_a_goal_atom():
    llm = ScriptedBackend(['{"verdict": "success", "feedback": "the log shows every step done"}'])
    r = await Validator(llm).review(check_goal(TABLE, FALLEN, GOAL, normalise=world_atom), FALLEN, log())
    assert r.verdict == "retry" and r.overruled and r.llm_verdict == "success"
    assert "(on green blue)" in r.feedback
    req = llm.requests[0]
    assert req.agent == "validator" and req.response_format == "json"
    text = req.messages[1].content
    assert "DOES NOT HOLD" in text and "put_block_onto(green_block, blue_block)" in text and "(on red green)" in text


async def test_llm_verdicts_when_the_facts_agree_or_cannot_tell():
    ok = check_goal(TABLE, TOWER, GOAL, normalise=world_atom)
    r = await Validator(ScriptedBackend(['{"verdict": "success", "feedback": "done"}'])).review(ok, TOWER, log())
    assert r.verdict == "success" and not r.overruled and r.source == "llm"
    r = await Validator(ScriptedBackend(['{"verdict": "critical", "feedback": "the arm is damaged"}'])).review(
        ok, TOWER, log())
    assert r.verdict == "critical" and r.feedback == "the arm is damaged"
    r = await Validator(ScriptedBackend(['{"verdict": "retry", "feedback": "do it again"}'])).review(ok, TOWER, log())
    assert r.verdict == "success" and r.overruled and r.llm_verdict == "retry"  # all goal atoms verified
    partial = check_goal(TABLE, TOWER, GOAL, unmapped=["(< (total-cost) 5)"], normalise=world_atom)
    r = await Validator(ScriptedBackend(
        ['```json\n{"verdict": "success", "feedback": "", "unverified": {"(< (total-cost) 5)": true}}\n```'])).review(
        partial, TOWER, log())
    assert r.verdict == "success" and r.unverified == [] and r.llm_judged == {"(< (total-cost) 5)": True}
    r = await Validator(ScriptedBackend(
        ['{"verdict": "success", "unverified": {"(< (total-cost) 5)": false}}'])).review(partial, TOWER, log())
    assert r.verdict == "retry" and r.unverified == ["(< (total-cost) 5)"]


async def test_bad_or_failed_llm_leaves_the_facts_in_charge():
    bad = check_goal(TABLE, FALLEN, GOAL, normalise=world_atom)
    r = await Validator(ScriptedBackend(["looks fine to me"])).review(bad, FALLEN, log())
    assert r.verdict == "retry" and "not the expected JSON" in r.feedback
    r = await Validator(ScriptedBackend([LLMUnavailable("down")])).review(bad, FALLEN, log())
    assert r.verdict == "retry" and "LLM failed" in r.feedback


def test_parse_validator_reply():
    assert parse_validator_reply('{"verdict": "retry", "feedback": "x"}')["verdict"] == "retry"
    assert parse_validator_reply('{"verdict": "maybe"}') is None
    assert parse_validator_reply("no json") is None
