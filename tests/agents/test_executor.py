"""The Action Executor: the deterministic mapper and the ReAct loop (scripted replies), against a
small symbolic stand-in for a world (no pybullet here; the physical runs are in
tests/ops/test_execution_ops.py).

The scripted replies stand in for an LLM: they test the loop (tool calls, observations, limits,
failure codes), never model capability.
"""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from tapas_mcp.agents.execution import (
    ActionExecutor,
    DeterministicMapper,
    RunSkillArgs,
    StepDone,
    StepFailed,
    WorldView,
    match_object,
)
from tapas_mcp.agents.turns import tool_spec
from tapas_mcp.llm import LLMUnavailable, ScriptedBackend, tool_reply
from tapas_mcp.world.models import SkillResult
from tapas_mcp.world.skills import load_definitions
from tests.agents.hanging import cancel_in_flight

pytestmark = pytest.mark.anyio

TABLE_KINDS = {"red": "block", "green": "block", "blue": "block", "table": "table"}
KITCHEN_KINDS = {"salmon": "item", "pie": "item", "fridge": "container", "microwave": "container",
                 "table": "surface", "counter": "surface"}
TABLE_FACTS = ["(clear blue)", "(clear green)", "(clear red)", "(handempty)", "(on-table blue)", "(on-table green)",
               "(on-table red)"]


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def view(world: str, only: set[str] | None = None) -> WorldView:
    skills = [s for s in load_definitions(world).values() if only is None or s.name in only]
    return WorldView(world=world, skills=skills, kinds=dict(TABLE_KINDS if world == "tabletop" else KITCHEN_KINDS))


class FakeTabletop:
    """Symbolic pick/place with the world's error codes (enough to test the executor's logic)."""

    def __init__(self, facts=TABLE_FACTS) -> None:
        self.facts = set(facts)
        self.calls: list[tuple[str, dict]] = []

    def _result(self, skill, args, ok, obs, error=None, before=None):
        return SkillResult(world="tabletop", skill=skill, args=args, success=ok, observation=obs, error=error,
                           facts=sorted(self.facts), added=sorted(self.facts - before), removed=sorted(before - self.facts))

    async def __call__(self, skill: str, args: dict) -> SkillResult:
        self.calls.append((skill, dict(args)))
        before = set(self.facts)
        f = self.facts
        if skill in ("pick", "pick_up", "unstack"):
            b = args.get("block")
            if b not in TABLE_KINDS or b == "table":
                return self._result(skill, args, False, f"no block named {b!r}", "unknown_object", before)
            if "(handempty)" not in f:
                return self._result(skill, args, False, "the hand is full", "hand_full", before)
            if f"(clear {b})" not in f:
                return self._result(skill, args, False, f"something is on {b}", "not_clear", before)
            below = [x.split()[2].rstrip(")") for x in f if x.startswith(f"(on {b} ")]
            f -= {f"(on-table {b})", f"(clear {b})", "(handempty)"} | {f"(on {b} {x})" for x in below}
            f |= {f"(holding {b})"} | {f"(clear {x})" for x in below}
            return self._result(skill, args, True, f"picked {b}", before=before)
        if skill in ("place", "stack", "put_down"):
            b, on = args.get("block"), args.get("on", "table")
            if f"(holding {b})" not in f:
                return self._result(skill, args, False, f"not holding {b}", "not_holding", before)
            if on != "table" and f"(clear {on})" not in f:
                return self._result(skill, args, False, f"{on} is not clear", "not_clear", before)
            f -= {f"(holding {b})", f"(clear {on})"}
            f |= {"(handempty)", f"(clear {b})", "(on-table " + b + ")" if on == "table" else f"(on {b} {on})"}
            return self._result(skill, args, True, f"placed {b} on {on}", before=before)
        return self._result(skill, args, False, f"no skill {skill!r}", "unknown_skill", before)


class FakeKitchen:
    """Only what the repairs need: acting needs (near x); grabbing from a closed container fails."""

    def __init__(self) -> None:
        self.facts = {"(closed fridge)", "(closed microwave)", "(handempty)", "(inside pie fridge)"}
        self.calls: list[tuple[str, dict]] = []

    async def __call__(self, skill: str, args: dict) -> SkillResult:
        self.calls.append((skill, dict(args)))
        f = self.facts

        def res(ok, obs, error=None):
            return SkillResult(world="kitchen", skill=skill, args=args, success=ok, observation=obs, error=error,
                               facts=sorted(f))

        if skill == "walk_to":
            f -= {x for x in f if x.startswith("(near ")}
            f.add(f"(near {args['target']})")
            return res(True, f"at the {args['target']}")
        target = args.get("container") or args.get("surface")
        if skill == "grab":
            inside = [x.split()[2].rstrip(")") for x in f if x.startswith(f"(inside {args['item']} ")]
            target = inside[0] if inside else None
        if target and f"(near {target})" not in f:
            return res(False, f"the agent is not near the {target}", "not_near")
        if skill == "open":
            f.discard(f"(closed {target})")
            f.add(f"(is_open {target})")
            return res(True, "opened")
        if skill == "grab":
            if target and f"(is_open {target})" not in f:
                return res(False, f"the {target} is closed", "container_closed")
            f -= {f"(inside {args['item']} {target})", "(handempty)"}
            f.add(f"(holding {args['item']})")
            return res(True, "grabbed")
        return res(True, "ok")


# ------------------------------------------------------------------------------ object names


@pytest.mark.parametrize("arg,expected", [
    ("red", "red"), ("Red", "red"), ("blue_block", "blue"), ("block-blue", "blue"), ("Green Block", "green"),
    ("fridge_305", "fridge"), ("kitchentable", "table"), ("h0", None), ("pos-0-1", None), ("b1", None), ("", None),
])
def test_match_object(arg, expected):
    names = list(TABLE_KINDS) + ["fridge", "microwave", "salmon"]
    assert match_object(arg, names) == expected


# ------------------------------------------------------------------------------ the deterministic mapper


@pytest.mark.parametrize("action,args,calls", [
    ("put_block_onto", ["green_block", "blue_block"], [("pick", {"block": "green"}), ("place", {"block": "green", "on": "blue"})]),
    ("move", ["green", "table", "blue"], [("pick", {"block": "green"}), ("place", {"block": "green", "on": "blue"})]),
    ("moveToTable", ["red"], [("pick", {"block": "red"}), ("place", {"block": "red", "on": "table"})]),
    ("pick-up", ["RED"], [("pick_up", {"block": "red"})]),
    ("grasp", ["green"], [("pick", {"block": "green"})]),
])
def test_mapper_grounds_differently_named_steps(action, args, calls):
    plan = DeterministicMapper(view("tabletop")).map(action, args, "", TABLE_FACTS)
    assert plan is not None and plan.calls == calls


def test_mapper_unstack_becomes_pick_without_an_unstack_skill():
    facts = ["(on red green)", "(clear red)", "(handempty)", "(on-table green)"]
    plan = DeterministicMapper(view("tabletop", {"pick", "place", "home"})).map("unstack", ["red", "green"], "", facts)
    assert plan.calls == [("pick", {"block": "red"})]
    # argument order of a domain's unstack(below, top) does not matter: the block on top is picked
    plan = DeterministicMapper(view("tabletop", {"pick", "place"})).map("take_off", ["green", "red"], "", facts)
    assert plan.calls == [("pick", {"block": "red"})]


def test_mapper_fixes_a_domain_argument_order_from_the_state():
    facts = ["(on red green)", "(clear red)", "(handempty)", "(on-table green)"]
    plan = DeterministicMapper(view("tabletop")).map("unstack", ["green", "red"], "", facts)
    assert plan.calls == [("unstack", {"block": "red", "below": "green"})]
    plan = DeterministicMapper(view("tabletop")).map("stack", ["blue", "green"], "", ["(holding green)", "(clear blue)"])
    assert plan.calls == [("stack", {"block": "green", "on": "blue"})]


def test_mapper_places_the_held_block():
    facts = ["(holding green)", "(clear blue)", "(on-table blue)"]
    plan = DeterministicMapper(view("tabletop", {"pick", "place"})).map("put_on", ["blue", "green"], "", facts)
    assert plan.calls == [("place", {"block": "green", "on": "blue"})]


def test_mapper_move_from_to_with_the_item_in_the_hand_is_no_guess():
    plan = DeterministicMapper(view("kitchen")).map("carry", ["pie", "fridge", "table"], "", ["(holding pie)"])
    assert plan is not None and plan.ambiguous is None and plan.calls == [("put_on", {"item": "pie", "surface": "table"})]


@pytest.mark.parametrize("action,args,calls", [
    ("go", ["agent", "table", "fridge_305"], [("walk_to", {"target": "fridge"})]),
    ("insert", ["salmon", "microwave_1"], [("grab", {"item": "salmon"}),
                                           ("put_in", {"item": "salmon", "container": "microwave"})]),
    ("turn_on", ["microwave_1"], [("switch_on", {"appliance": "microwave"})]),
    ("heat_item", ["salmon", "microwave_1"], [("switch_on", {"appliance": "microwave"}), ("wait", {"seconds": 5.0})]),
    ("wait", ["7"], [("wait", {"seconds": 7.0})]),
    ("close_door", ["fridge"], [("close", {"container": "fridge"})]),
])
def test_mapper_kitchen(action, args, calls):
    plan = DeterministicMapper(view("kitchen")).map(action, args, "", ["(handempty)"])
    assert plan is not None and plan.calls == calls


def test_mapper_uses_the_instruction_text_when_arguments_do_not_map():
    plan = DeterministicMapper(view("tabletop")).map("act", ["b1", "b2"], "Stack the red block on the blue block.",
                                                      TABLE_FACTS)
    assert plan is not None and plan.calls[-1] == ("place", {"block": "red", "on": "blue"})


def test_mapper_returns_none_for_what_it_cannot_ground():
    m = DeterministicMapper(view("tabletop"))
    assert m.map("teleport", ["red"], "", TABLE_FACTS) is None
    assert m.map("move", ["b1", "b2", "b3"], "", TABLE_FACTS) is None


# ------------------------------------------------------------------------------ executing without an LLM


async def test_deterministic_step_runs_the_mapped_skills():
    world = FakeTabletop()
    ex = ActionExecutor(view("tabletop"), world)
    rec = await ex.execute_step(0, "put_block_onto", ["green_block", "blue_block"], "Put green on blue.", TABLE_FACTS)
    assert rec.status == "done" and rec.grounded_by == "deterministic" and rec.llm_calls == 0
    assert [c.skill for c in rec.calls] == ["pick", "place"] and all(c.success for c in rec.calls)
    assert "(on green blue)" in world.facts and rec.thoughts[0].startswith("mapped:")


async def test_failures_surface_a_clear_code():
    facts = ["(on red green)", "(clear red)", "(handempty)", "(on-table green)", "(on-table blue)", "(clear blue)"]
    world = FakeTabletop(facts)
    ex = ActionExecutor(view("tabletop"), world)
    rec = await ex.execute_step(0, "pick_up", ["green"], "Pick up green.", facts)
    assert rec.status == "failed" and rec.error == "not_clear" and "pick_up" in rec.reason
    rec = await ex.execute_step(1, "teleport", ["red"], "Teleport red.", facts)
    assert rec.status == "failed" and rec.error == "unmappable_step" and "skills:" in rec.reason


async def test_deterministic_repairs_walk_and_open():
    world = FakeKitchen()
    ex = ActionExecutor(view("kitchen"), world)
    rec = await ex.execute_step(0, "take_from", ["pie", "fridge_305"], "Take the pie from the fridge.",
                                sorted(world.facts))
    assert rec.status == "done", rec
    # not near the fridge -> walk there; then the fridge is closed -> open it; then the grab works
    assert [c[0] for c in world.calls] == ["grab", "walk_to", "grab", "open", "grab"]
    assert [c.error for c in rec.calls] == ["not_near", None, "container_closed", None, None]
    assert "repair" in rec.thoughts[1] and rec.calls[-1].success


async def test_turn_limit_bounds_the_deterministic_step():
    world = FakeKitchen()
    ex = ActionExecutor(view("kitchen"), world, max_turns=2)
    rec = await ex.execute_step(0, "take_from", ["pie", "fridge"], "Take the pie.", sorted(world.facts))
    assert rec.status == "failed" and rec.error == "not_near" and len(world.calls) <= 2


# ------------------------------------------------------------------------------ ReAct with scripted replies


async def test_react_grounds_a_step_the_mapper_can_only_guess():
    """The step's arguments name nothing in the world (the mapper would read the objects from the
    text: a guess), so the LLM grounds it."""
    world = FakeTabletop()
    llm = ScriptedBackend([
        tool_reply("run_skill", text="move(b, from, to) is a pick followed by a place.", skill="pick",
                   args={"block": "green"}),
        tool_reply("run_skill", text="Holding green; now place it on blue.", skill="place", args=["green", "blue"]),
        tool_reply("step_done", summary="green is on blue"),
    ])
    ex = ActionExecutor(view("tabletop"), world, backend=llm)
    rec = await ex.execute_step(0, "move", ["b7", "b9"], "Move the green block onto the blue block.", TABLE_FACTS)
    assert rec.status == "done" and rec.grounded_by == "llm" and rec.summary == "green is on blue"
    assert rec.llm_calls == 3 and "read from the instruction text" in rec.grounding
    assert [(c.skill, c.args) for c in rec.calls] == [("pick", {"block": "green"}),
                                                      ("place", {"block": "green", "on": "blue"})]
    assert rec.thoughts == ["move(b, from, to) is a pick followed by a place.", "Holding green; now place it on blue."]
    first = llm.requests[0]
    assert first.agent == "executor" and {t.name for t in first.tools} == {"run_skill", "step_done", "step_failed"}
    user = first.messages[1].content
    assert "Move the green block onto the blue block." in user and "move(b7, b9)" in user
    assert "place(block: block, on: support)" in user and "(on-table red)" in user
    obs = llm.requests[1].messages[-1]
    assert obs.role == "tool" and '"success": true' in obs.content and "(holding green)" in obs.content


async def test_react_accepts_arguments_as_json_text():
    llm = ScriptedBackend([tool_reply("run_skill", skill="pick", args='{"block": "red"}'),
                           tool_reply("step_done", summary="holding red")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "done" and rec.calls[0].args == {"block": "red"}


async def test_react_failure_codes():
    world = FakeTabletop()
    llm = ScriptedBackend([tool_reply("run_skill", skill="fly", args={}), tool_reply("step_failed", reason="no such skill")])
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(0, "fly", ["red"], "Fly.", TABLE_FACTS)
    assert rec.status == "failed" and rec.error == "unknown_skill" and rec.reason == "no such skill"

    llm = ScriptedBackend([tool_reply("run_skill", skill="place", args={"block": "red", "on": "blue"}),
                           tool_reply("step_done", summary="done (it was not)")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red", "blue"], "Stack red on blue.", TABLE_FACTS)
    assert rec.status == "failed" and rec.error == "not_holding" and "step_done was called" in rec.reason

    llm = ScriptedBackend([tool_reply("run_skill", skill="pick", args={"block": "red"})] * 3)
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm, max_turns=3).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "failed" and rec.error == "turn_limit" and rec.turns == 3

    llm = ScriptedBackend([tool_reply("step_failed", reason="cannot")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.error == "step_failed" and not rec.calls


async def test_react_nudges_once_then_gives_up_on_prose():
    llm = ScriptedBackend(["I think I should pick red.", "Still thinking."])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "failed" and rec.error == "turn_limit" and llm.calls == 2
    assert "Call a tool" in llm.requests[1].messages[-1].content


async def test_react_unknown_tool_is_answered_and_the_loop_goes_on():
    llm = ScriptedBackend([tool_reply("teleport", block="red"), tool_reply("run_skill", skill="pick", args={"block": "red"}),
                           tool_reply("step_done", summary="ok")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "done" and "unknown tool" in llm.requests[1].messages[-1].content


async def test_llm_error_falls_back_to_the_mapper_and_says_so():
    llm = ScriptedBackend([LLMUnavailable("provider down")])
    world = FakeTabletop()
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(  # slot_9: a guess -> the LLM
        0, "put_block_onto", ["red", "green", "slot_9"], "Put red on green.", TABLE_FACTS)
    assert rec.status == "done" and rec.grounded_by == "deterministic_fallback" and "(on red green)" in world.facts
    assert "LLM failed" in rec.thoughts[0] and "after an LLM error" in rec.summary


async def test_validator_feedback_and_earlier_steps_reach_the_prompt():
    llm = ScriptedBackend([tool_reply("step_done", summary="nothing to do")] * 2)
    ex = ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm)
    await ex.execute_step(0, "noop", [], "Wait.", TABLE_FACTS)
    await ex.execute_step(1, "noop", [], "Wait again.", TABLE_FACTS, feedback="green fell off blue: restack it")
    user = llm.requests[1].messages[1].content
    assert "green fell off blue: restack it" in user and "step 1 noop(): done" in user
    first = llm.requests[0].messages[1].content  # no feedback, no earlier steps: their sections are left out
    assert "Feedback" not in first and "Earlier steps" not in first and "deterministic mapper" not in first


async def test_the_executors_messages_are_its_prompt_files(edit_prompt):
    edit_prompt("executor.user", "Do {{NUMBER}}: {{TEXT}} as {{STEP}} in {{WORLD}}.\n\nBefore: {{EARLIER}}")
    edit_prompt("executor.nudge", "Use a tool, please.")
    llm = ScriptedBackend(["I think I should pick red.", tool_reply("step_done", summary="ok"),
                           tool_reply("step_done", summary="ok")])
    ex = ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm)
    await ex.execute_step(0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    await ex.execute_step(1, "noop", [], "Wait.", TABLE_FACTS)
    assert llm.requests[0].messages[1].content == "Do 1: Pick red. as frobnicate(red) in tabletop."
    assert llm.requests[1].messages[-1].content == "Use a tool, please."
    assert llm.requests[2].messages[1].content == ("Do 2: Wait. as noop() in tabletop.\n\n"
                                                   "Before: - step 1 frobnicate(red): done")


# ------------------------------------------------------------------------------ deterministic first, LLM when needed


async def test_with_an_llm_a_step_the_mapper_grounds_costs_no_llm_call():
    llm = ScriptedBackend([])  # any LLM call would raise LLMScriptExhausted
    world = FakeTabletop()
    ex = ActionExecutor(view("tabletop"), world, backend=llm)
    recs = [await ex.execute_step(0, "put_block_onto", ["green_block", "blue_block"], "Put green on blue.",
                                  sorted(world.facts)),
            await ex.execute_step(1, "move", ["red", "table", "green"], "Move red from the table onto green.",
                                  sorted(world.facts))]
    assert [r.status for r in recs] == ["done", "done"] and llm.calls == 0
    assert [r.grounded_by for r in recs] == ["deterministic", "deterministic"] and all(r.llm_calls == 0 for r in recs)
    assert {"(on green blue)", "(on red green)"} <= world.facts


async def test_internal_arguments_do_not_make_a_step_ambiguous():
    llm = ScriptedBackend([])
    world = FakeTabletop()
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(
        0, "stack_at", ["green", "blue", "h1"], "Stack green on blue.", sorted(world.facts), internal=["h1"])
    assert rec.grounded_by == "deterministic" and rec.status == "done" and llm.calls == 0


@pytest.mark.parametrize("action,args,text,why", [
    ("put_block_onto", ["green", "blue", "slot_3"], "Put green on blue.", "slot_3 name no object"),
    ("act", ["b1", "b2"], "Stack the red block on the blue block.", "read from the instruction text"),
    ("frobnicate", ["red"], "Pick up red.", "names no skill intent"),
    ("take", ["red", "green"], "Take red and green.", "not settled by the state"),
    ("move", ["green", "red", "blue"], "Move green from red to blue.", "not settled by the state"),
])
def test_the_mapper_says_when_its_grounding_is_a_guess(action, args, text, why):
    plan = DeterministicMapper(view("tabletop")).map(action, args, text, TABLE_FACTS)
    assert plan is not None and plan.ambiguous and why in plan.ambiguous, plan


async def test_an_ambiguous_step_goes_to_the_llm():
    llm = ScriptedBackend([tool_reply("run_skill", skill="pick", args={"block": "red"}),
                           tool_reply("run_skill", skill="place", args={"block": "red", "on": "blue"}),
                           tool_reply("step_done", summary="red on blue")])
    world = FakeTabletop()
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(
        0, "act", ["b1", "b2"], "Stack the red block on the blue block.", TABLE_FACTS)
    assert rec.grounded_by == "llm" and rec.status == "done" and llm.calls == 3 and rec.llm_calls == 3
    assert "(on red blue)" in world.facts and "read from the instruction text" in rec.grounding


async def test_a_failing_skill_hands_the_step_to_the_react_loop():
    """pick_up(green) fails with not_clear (red is on it; the mapper has no repair for that): the
    LLM sees what was tried and clears green first."""
    facts = ["(on red green)", "(clear red)", "(handempty)", "(on-table green)", "(on-table blue)", "(clear blue)"]
    world = FakeTabletop(facts)
    llm = ScriptedBackend([
        tool_reply("run_skill", text="red is on green: move it away first.", skill="pick", args={"block": "red"}),
        tool_reply("run_skill", skill="place", args={"block": "red", "on": "table"}),
        tool_reply("run_skill", skill="pick_up", args={"block": "green"}),
        tool_reply("step_done", summary="holding green"),
    ])
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(
        0, "pick_up", ["green"], "Pick up green.", facts)
    assert rec.status == "done" and rec.grounded_by == "llm_recovery" and llm.calls == 4
    assert [(c.skill, c.success) for c in rec.calls] == [("pick_up", False), ("pick", True), ("place", True),
                                                         ("pick_up", True)]
    user = llm.requests[0].messages[1].content
    assert "The deterministic mapper grounded this step" in user and "FAILED not_clear" in user
    assert "(holding green)" in world.facts and "not_clear" in rec.grounding


async def test_a_repair_the_mapper_knows_needs_no_llm():
    llm = ScriptedBackend([])
    world = FakeKitchen()
    rec = await ActionExecutor(view("kitchen"), world, backend=llm).execute_step(
        0, "take_from", ["pie", "fridge_305"], "Take the pie from the fridge.", sorted(world.facts))
    assert rec.status == "done" and rec.grounded_by == "deterministic" and llm.calls == 0


async def test_a_heat_step_whose_effect_is_not_observed_fails():
    world = FakeKitchen()  # its wait heats nothing
    rec = await ActionExecutor(view("kitchen"), world).execute_step(
        0, "heat_item", ["salmon", "microwave"], "Heat the salmon.", sorted(world.facts))
    assert rec.status == "failed" and rec.error == "effect_not_observed" and "(heated salmon)" in rec.reason


async def test_an_llm_error_during_recovery_fails_the_step_with_the_skills_error():
    facts = ["(on red green)", "(clear red)", "(handempty)", "(on-table green)"]
    llm = ScriptedBackend([LLMUnavailable("provider down")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(facts), backend=llm).execute_step(
        0, "pick_up", ["green"], "Pick up green.", facts)
    assert rec.status == "failed" and rec.error == "not_clear" and rec.grounded_by == "llm_recovery"
    assert "the LLM executor failed" in rec.reason and llm.calls == 1


async def test_an_effect_the_world_does_not_show_goes_to_the_llm():
    world = FakeKitchen()
    llm = ScriptedBackend([tool_reply("step_failed", reason="the salmon is not in the microwave")])
    rec = await ActionExecutor(view("kitchen"), world, backend=llm).execute_step(
        0, "heat_item", ["salmon", "microwave"], "Heat the salmon.", sorted(world.facts))
    assert rec.grounded_by == "llm_recovery" and rec.status == "failed" and llm.calls == 1
    assert "effect_not_observed" in llm.requests[0].messages[1].content


# ------------------------------------------------------------------------------ the ReAct loop on agents/turns.py


async def test_the_tools_offered_are_the_argument_models_specs():
    llm = ScriptedBackend([tool_reply("step_done", summary="ok")])
    await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm, max_tokens=321, workspace="ws9").execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    req = llm.requests[0]
    assert req.tools == [tool_spec("run_skill", RunSkillArgs), tool_spec("step_done", StepDone),
                         tool_spec("step_failed", StepFailed)]
    run = req.tools[0].parameters
    assert run["required"] == ["skill"] and run["properties"]["args"]["type"] == "object"
    assert req.tools[1].parameters["required"] == ["summary"] and req.tools[2].parameters["required"] == ["reason"]
    assert req.metadata == {"agent": "executor", "workspace": "ws9"} and req.max_tokens == 321
    assert req.tool_choice == "auto"


@pytest.mark.parametrize("args,parsed", [
    ({"block": "red"}, {"block": "red"}), ('{"block": "red"}', {"block": "red"}), (["red", "blue"], ["red", "blue"]),
    ('["red"]', ["red"]), (None, {}), ("", {}), ("null", {}), ("{not json", None), (7, None),
])
def test_run_skill_arguments_accept_an_object_json_text_or_a_list(args, parsed):
    if parsed is None:
        with pytest.raises(ValidationError):
            RunSkillArgs.model_validate({"skill": "pick", "args": args})
    else:
        assert RunSkillArgs.model_validate({"skill": "pick", "args": args}).args == parsed


async def test_invalid_run_skill_arguments_are_a_tool_error_and_the_step_goes_on():
    world = FakeTabletop()
    llm = ScriptedBackend([tool_reply("run_skill", args={"block": "red"}),  # no skill
                           tool_reply("run_skill", skill="pick", args="{not json"),
                           tool_reply("run_skill", skill="pick", args={"block": "red"}),
                           tool_reply("step_done", summary="holding red")])
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "done" and rec.llm_calls == 4 and world.calls == [("pick", {"block": "red"})]
    first, second = llm.requests[1].messages[-1], llm.requests[2].messages[-1]
    assert first.role == "tool" and first.is_error and "run_skill needs the argument(s) skill" in first.content
    assert second.is_error and "args" in second.content


async def test_step_done_or_failed_without_their_argument_still_end_the_step():
    llm = ScriptedBackend([tool_reply("step_failed")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "failed" and rec.reason == "the executor gave up" and llm.calls == 1


async def test_a_later_call_of_a_turn_that_ended_the_step_does_not_run():
    world = FakeTabletop()
    llm = ScriptedBackend([{"text": "", "tool_calls": [{"name": "step_failed", "arguments": {"reason": "no"}},
                                                       {"name": "run_skill", "arguments": {"skill": "pick"}}]}])
    rec = await ActionExecutor(view("tabletop"), world, backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.status == "failed" and rec.reason == "no" and world.calls == []


async def test_an_llm_error_mid_step_counts_the_failed_call():
    llm = ScriptedBackend([tool_reply("run_skill", text="pick it", skill="pick", args={"block": "red"}),
                           LLMUnavailable("provider down")])
    rec = await ActionExecutor(view("tabletop"), FakeTabletop(), backend=llm).execute_step(
        0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)
    assert rec.llm_calls == 2 and rec.thoughts[0] == "pick it" and "LLM failed" in rec.thoughts[1]


async def test_cancelling_a_step_cancels_the_llm_call_in_flight():
    executors = []

    async def step(backend):
        executors.append(ActionExecutor(view("tabletop"), FakeTabletop(), backend=backend))
        await executors[0].execute_step(0, "frobnicate", ["red"], "Pick red.", TABLE_FACTS)

    assert await cancel_in_flight(step) == ["executor"]
    assert executors[0].observations == []  # the step was not recorded as run
