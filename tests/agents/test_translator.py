"""Plan abstraction (translate_plan): the deterministic template on real LLM+P plans, the translator
LLM path with a scripted backend (good reply, malformed -> retry -> fallback, count mismatch, LLM
down), and the operation behind the tool (errors, per-plan cache, LLM selection).

Scripted replies stand in for an LLM: they test the validation and fallback logic, not capability.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from tapas_mcp.agents import translator as tr
from tapas_mcp.agents.translator import (
    action_signatures,
    parse_pddl_signatures,
    template_instructions,
    translate_steps,
)
from tapas_mcp.errors import InvalidInput, NotFound
from tapas_mcp.llm import LLMAuthError, LLMBadResponse, LLMUnavailable, ScriptedBackend
from tapas_mcp.ops import planning_ops, translate_ops
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.planning import api
from tapas_mcp.results import ModelSummary, PlanStep
from tests.agents.conftest import Agents
from tests.agents.hanging import cancel_in_flight

pytestmark = pytest.mark.anyio

LLMP = Path(__file__).resolve().parents[2].parent / "shared" / "benchmarks" / "llmp"


def _domain(name: str) -> str:
    path = LLMP / name / "domain.pddl"
    if not path.is_file():
        pytest.skip(f"LLM+P data not found at {path}")
    return path.read_text()


def _problem(name: str, n: int) -> str:
    return (LLMP / name / "problems" / f"p{n:02d}.pddl").read_text()


def _steps(*calls: tuple[str, list[str]]) -> list[PlanStep]:
    return [PlanStep(index=i, action=a, args=list(args)) for i, (a, args) in enumerate(calls)]


def _mentions(text: str, name: str) -> bool:
    return tr._mentions(text, name)


_PLANS: dict[tuple[str, int], list[PlanStep]] = {}


async def _plan(rt, name: str, n: int) -> list[PlanStep]:
    """A real plan of an LLM+P problem (solved once per session)."""
    if (name, n) not in _PLANS:
        res = await api.solve_pddl(rt.pool, rt.settings, _domain(name), _problem(name, n), timeout_s=60)
        assert res.status == "solved" and res.plan, res
        _PLANS[name, n] = res.plan
    return _PLANS[name, n]


def _reply(texts: list[str], start: int = 0) -> str:
    return json.dumps({"instructions": [{"index": start + i, "text": t} for i, t in enumerate(texts)]})


# ------------------------------------------------------------------------------ template


def test_paper_example_exact_sentence_and_omitted_height():
    sig = parse_pddl_signatures(_domain("termes"))
    assert sig["move"] == [("from", "position"), ("to", "position"), ("h", "numb")]
    [ins] = template_instructions(_steps(("move", ["pos-0-1", "pos-0-2", "h0"])), sig)
    assert ins.text == "Move from position pos-0-1 to position pos-0-2."
    assert ins.omitted == ["h0"] and ins.args == ["pos-0-1", "pos-0-2", "h0"] and ins.action == "move"


def test_the_papers_whole_figure():
    """Fig. 'A structured plan translated into natural language' (names with underscores, as printed)."""
    steps = _steps(("move", ["pos-0-1", "pos-0-2", "h0"]), ("place_block", ["pos-0-2", "pos-0-3", "h0", "h1"]),
                   ("remove_block", ["pos-0-2", "pos-0-3", "h0", "h1"]))
    out = template_instructions(steps, parse_pddl_signatures(_domain("termes")))
    assert [i.text for i in out] == [
        "Move from position pos-0-1 to position pos-0-2.",
        "Place a block at position pos-0-3 from position pos-0-2.",
        "Remove a block at position pos-0-3 from position pos-0-2.",
    ]
    assert [i.omitted for i in out] == [["h0"], ["h0", "h1"], ["h0", "h1"]]


async def test_termes_plan_omits_every_height_and_keeps_every_position(rt):
    steps = await _plan(rt, "termes", 1)
    out = template_instructions(steps, parse_pddl_signatures(_domain("termes")))
    assert [i.index for i in out] == [s.index for s in steps]
    for ins, step in zip(out, steps):
        numbs = [a for a in step.args if a.startswith("n")]
        positions = [a for a in step.args if a.startswith("pos-")]
        assert ins.omitted == numbs, (step, ins)
        assert all(_mentions(ins.text, p) for p in positions), (step, ins)
        assert not any(_mentions(ins.text, n) for n in numbs), (step, ins)
        assert ins.text[0].isupper() and ins.text.endswith(".")
    expected = {"move-up": "Move up from position {0} to position {2}.",
                "move-down": "Move down from position {0} to position {2}.",
                "move": "Move from position {0} to position {1}.",
                "place-block": "Place a block at position {1} from position {0}.",
                "remove-block": "Remove a block at position {1} from position {0}.",
                "create-block": "Create a block at position {0}.", "destroy-block": "Destroy a block at position {0}."}
    for s, ins in zip(steps, out):
        assert ins.text == expected[s.action].format(*s.args), s
    assert {"move-up", "place-block", "move"} <= {s.action for s in steps}


async def test_blocksworld_plan_sentences(rt):
    steps = await _plan(rt, "blocksworld", 2)
    sig = parse_pddl_signatures(_domain("blocksworld"))
    texts = {s.text(): i.text for s, i in zip(steps, template_instructions(steps, sig))}
    expected = {"unstack": "Unstack {0} from {1}.", "stack": "Stack {0} on {1}.", "pickup": "Pick up {0}.",
                "putdown": "Put down {0}."}
    seen = set()
    for s in steps:
        assert texts[s.text()] == expected[s.action].format(*s.args)
        seen.add(s.action)
    assert {"unstack", "stack"} <= seen


async def test_grippers_plan_names_the_robot_room_and_gripper(rt):
    steps = await _plan(rt, "grippers", 2)
    out = template_instructions(steps, parse_pddl_signatures(_domain("grippers")))
    for s, ins in zip(steps, out):
        assert ins.omitted == []
        if s.action == "move":
            r, a, b = s.args
            assert ins.text == f"Robot {r}: move from {a} to {b}."
        elif s.action == "pick":
            r, obj, room, g = s.args
            assert ins.text == f"Robot {r}: pick {obj} in {room} with {g}."
        else:
            r, obj, room, g = s.args
            assert ins.text == f"Robot {r}: drop {obj} in {room} with {g}."


def test_other_domains_read_sensibly():
    cases = {
        "barman": [("fill-shot", ["shot4", "ingredient1", "right", "left", "dispenser1"],
                    "Fill shot4 with hand right and hand left from dispenser1 (ingredient1).", []),
                   ("pour-shot-to-clean-shaker", ["shot4", "ingredient1", "shaker1", "right", "l0", "l1"],
                    "Pour shot4 to clean shaker1 with hand right (ingredient1).", ["l0", "l1"])],
        "floortile": [("up", ["robot1", "tile_0-2", "tile_1-2"], "Robot robot1: move up from tile_0-2 to tile_1-2.", []),
                      ("change-color", ["robot2", "black", "white"], "Robot robot2: change color from black to white.",
                       []),
                      ("paint-up", ["robot2", "tile_4-3", "tile_3-3", "black"],
                       "Robot robot2: paint up tile_4-3 from tile_3-3 with color black.", [])],
        "tyreworld": [("fetch", ["wrench", "boot"], "Fetch wrench from container boot.", []),
                      ("remove-wheel", ["w1", "the-hub1"], "Remove wheel w1 from the-hub1.", []),
                      ("loosen", ["nuts1", "the-hub1"], "Loosen nuts1 on the-hub1.", [])],
        "storage": [("go-out", ["hoist0", "depot48-1-1", "loadarea"],
                     "Hoist hoist0: go out from storearea depot48-1-1 to transitarea loadarea.", []),
                    ("lift", ["hoist0", "crate0", "container-0-0", "loadarea", "container0"],
                     "Hoist hoist0: lift crate0 from storearea container-0-0 at loadarea in place container0.", [])],
    }
    for domain, rows in cases.items():
        sig = parse_pddl_signatures(_domain(domain))
        steps = _steps(*[(a, args) for a, args, _, _ in rows])
        for ins, (_, _, text, omitted) in zip(template_instructions(steps, sig), rows):
            assert (ins.text, ins.omitted) == (text, omitted), domain


def test_without_signatures_plain_form_still_omits_counters():
    out = template_instructions(_steps(("move", ["pos-0-1", "pos-0-2", "h0"]), ("pick-up", ["b1"]), ("noop", [])))
    assert [i.text for i in out] == ["Move pos-0-1, pos-0-2.", "Pick up b1.", "Noop."]
    assert out[0].omitted == ["h0"]
    # an action the signatures do not know, or the wrong arity, falls back to the plain form
    sig = {"move": [("from", "position"), ("to", "position")]}
    assert template_instructions(_steps(("move", ["a", "b", "c"])), sig)[0].text == "Move a, b, c."
    assert template_instructions(_steps(("Move", ["a", "b"])), sig)[0].text == "Move from position a to position b."


def test_signatures_from_summary_and_up_numeric_types():
    summary = ModelSummary.model_validate({"actions": [
        {"name": "pick_up", "params": [{"name": "b", "type": "Block"}]},
        {"name": "stack", "params": [{"name": "b", "type": "Block"}, {"name": "under", "type": "Block"}]},
        {"name": "climb", "params": [{"name": "to", "type": "Step"}, {"name": "k", "type": "int[0,5]"}]},
    ]})
    sig = action_signatures(summary)
    assert sig == action_signatures(summary.model_dump()) == action_signatures({"summary": summary.model_dump()})
    out = template_instructions(_steps(("pick_up", ["green_block"]), ("stack", ["green_block", "red_block"]),
                                       ("climb", ["s1", "3"])), sig)
    assert [i.text for i in out[:2]] == ["Pick up green_block.", "Stack green_block on red_block."]
    assert out[2].omitted == ["3"]
    assert action_signatures(None) == {} and action_signatures({"actions": "nonsense"}) == {}


def test_pddl_signature_parser_handles_untyped_either_and_comments():
    sig = parse_pddl_signatures("""
    (define (domain d) ; (:action fake :parameters (?no))
      (:action GO :parameters (?from ?to - (either room hall) ?r) :effect ())
      (:durative-action fly :parameters (?p - plane ?c - city) :duration (= ?duration 1)))""")
    assert sig == {"go": [("from", "room"), ("to", "room"), ("r", "object")], "fly": [("p", "plane"), ("c", "city")]}


# ------------------------------------------------------------------------------ LLM path

TERMES_SIG = {"move": [("from", "position"), ("to", "position"), ("h", "numb")],
              "create-block": [("p", "position")]}
STEPS = _steps(("create-block", ["pos-0-0"]), ("move", ["pos-0-0", "pos-0-1", "n0"]))
GOOD = ["Create a block at position pos-0-0.", "Walk from position pos-0-0 over to position pos-0-1."]


async def test_llm_good_reply_is_used_with_template_omissions():
    backend = ScriptedBackend([_reply(GOOD)])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend, task="build a tower")
    assert out.source == "llm" and out.warnings == []
    assert [i.text for i in out.instructions] == GOOD
    assert out.instructions[1].omitted == ["n0"] and out.instructions[1].args == ["pos-0-0", "pos-0-1", "n0"]
    req = backend.requests[0]
    assert req.agent == "translator" and req.response_format == "json"
    assert "Plan Translator" in req.messages[0].content and "{{" not in req.messages[0].content
    user = req.messages[1].content
    assert "build a tower" in user and "move(pos-0-0, pos-0-1, n0)" in user and "omit: n0" in user
    assert "move(from: position, to: position, h: numb)" in user


async def test_the_translators_messages_are_its_prompt_files_and_carry_the_workspace(edit_prompt):
    edit_prompt("translator.user", "Task: {{TASK}}\n\n{{COUNT}} steps from {{FIRST}}:\n{{STEPS}}")
    edit_prompt("translator.retry", "Try again:\n{{PROBLEMS}}")
    backend = ScriptedBackend(["not json", _reply(GOOD)])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend, workspace="ws-7")
    assert out.source == "llm" and backend.calls == 2
    first, retry = backend.requests
    assert first.messages[1].content == ("2 steps from 0:\n0. create-block(pos-0-0)  draft: Create a block at "
                                         "position pos-0-0.\n1. move(pos-0-0, pos-0-1, n0)  omit: n0  draft: "
                                         + template_instructions(STEPS, TERMES_SIG)[1].text)
    assert retry.messages[-1].content.startswith("Try again:\n- the reply is not JSON")
    assert first.metadata == retry.metadata == {"agent": "translator", "workspace": "ws-7"}


async def test_llm_fenced_reply_and_bare_list_are_accepted():
    fenced = "Sure:\n```json\n" + _reply(GOOD) + "\n```"
    bare = json.dumps([{"index": i, "text": t} for i, t in enumerate(GOOD)])
    numbered = _reply([f"{n}. {t}" for n, t in enumerate(GOOD, 1)])
    for reply in (fenced, bare, numbered):
        out = await translate_steps(STEPS, actions=TERMES_SIG, backend=ScriptedBackend([reply]))
        assert out.source == "llm" and [i.text for i in out.instructions] == GOOD


async def test_malformed_reply_retried_with_feedback_then_template_with_warning():
    backend = ScriptedBackend(["I moved the robot around.", '{"instructions": "nope"}'])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert backend.calls == 2
    assert out.source == "template"
    assert [i.text for i in out.instructions] == [i.text for i in template_instructions(STEPS, TERMES_SIG)]
    assert len(out.warnings) == 1 and "rejected twice" in out.warnings[0] and "template" in out.warnings[0]
    retry = backend.requests[1].messages
    assert retry[-2].role == "assistant" and retry[-2].content == "I moved the robot around."
    assert retry[-1].role == "user" and "cannot be used" in retry[-1].content and "JSON" in retry[-1].content


async def test_malformed_then_good_reply_uses_the_retry_and_says_so():
    backend = ScriptedBackend(["not json", _reply(GOOD)])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert out.source == "llm" and [i.text for i in out.instructions] == GOOD
    assert backend.calls == 2 and "first reply was rejected" in out.warnings[0]


async def test_count_mismatch_is_rejected():
    extra = _reply([*GOOD, "Celebrate at position pos-0-1."])
    backend = ScriptedBackend([extra, _reply(GOOD[:1])])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert out.source == "template" and backend.calls == 2
    feedback = backend.requests[1].messages[-1].content
    assert "3 instructions; the plan has 2 steps" in feedback
    assert "1 instructions; the plan has 2 steps" in out.warnings[0]


@pytest.mark.parametrize("reply,problem", [
    (json.dumps({"instructions": [{"index": 1, "text": GOOD[1]}, {"index": 0, "text": GOOD[0]}]}), "expected 0"),
    (_reply([GOOD[0], "   "]), "has no text"),
    (_reply([GOOD[0], "Move from position pos-0-0 to position pos-0-1 at height n0."]), "leave out"),
    (_reply([GOOD[0], "Move to the next position."]), "keep the object name"),
    (_reply([GOOD[0], "x pos-0-0 pos-0-1 " * 40]), "longer than"),
])
async def test_invalid_entries_are_rejected(reply, problem):
    _texts, problems = tr.parse_translation(reply, STEPS, template_instructions(STEPS, TERMES_SIG))
    assert any(problem in p for p in problems), problems


@pytest.mark.parametrize("error", [LLMUnavailable("connection refused"), LLMAuthError("401 bad key")])
async def test_llm_transport_error_falls_back_at_once_and_says_so(error):
    backend = ScriptedBackend([error])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert backend.calls == 1 and out.source == "template"
    assert error.code in out.warnings[0] and "could not be used" in out.warnings[0]


async def test_bad_response_error_counts_as_a_malformed_reply():
    backend = ScriptedBackend([LLMBadResponse("truncated JSON"), _reply(GOOD)])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert out.source == "llm" and backend.calls == 2


async def test_an_unreadable_first_reply_is_retried_with_the_reason_as_feedback():
    backend = ScriptedBackend([LLMBadResponse("truncated JSON"), _reply(GOOD)])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend, max_tokens=99)
    assert out.source == "llm" and "first reply was rejected" in out.warnings[0]
    retry = backend.requests[1]
    assert [m.role for m in retry.messages] == ["system", "user", "assistant", "user"]
    assert retry.messages[2].content == "(unreadable)" and "could not be read (truncated JSON)" in retry.messages[3].content
    assert retry.metadata["agent"] == "translator" and retry.max_tokens == 99 and retry.tools == []


@pytest.mark.parametrize("second,warning", [(LLMBadResponse("again"), "rejected twice"),
                                            (LLMUnavailable("gone"), "could not be used")])
async def test_a_failing_retry_gives_the_template_never_an_error(second, warning):
    backend = ScriptedBackend(["not json", second])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert out.source == "template" and backend.calls == 2 and warning in out.warnings[0]


async def test_the_rejected_reply_is_sent_back_cut_to_size():
    backend = ScriptedBackend(["x" * 9000, "still not json"])
    out = await translate_steps(STEPS, actions=TERMES_SIG, backend=backend)
    assert out.source == "template" and backend.requests[1].messages[2].content == "x" * 8000


async def test_cancelling_a_translation_cancels_the_llm_call_in_flight():
    assert await cancel_in_flight(lambda b: translate_steps(STEPS, actions=TERMES_SIG, backend=b)) == ["translator"]


async def test_no_backend_or_no_steps_is_the_template():
    assert (await translate_steps(STEPS, actions=TERMES_SIG)).source == "template"
    backend = ScriptedBackend([])
    out = await translate_steps([], backend=backend)
    assert out.instructions == [] and backend.calls == 0


# ------------------------------------------------------------------------------ the operation


def _no_llm() -> LLMServices:
    return LLMServices(env={})


def _llm(replies) -> tuple[LLMServices, Agents]:
    agents = Agents(translator=list(replies))
    return LLMServices(agents, env={}), agents


async def _pddl_ws(rt, domain="termes", n=1):
    out = await planning_ops.solve(rt, domain_pddl=_domain(domain), problem_pddl=_problem(domain, n))
    return out.workspace, out.plan_id, out.result.plan


async def test_ops_template_from_stored_pddl_and_cache_reuse(rt):
    ws, pid, plan = await _pddl_ws(rt)
    res = await translate_ops.translate_plan(rt, ws, services=_no_llm())
    assert res.workspace == ws and res.plan_id == pid and res.source == "template" and not res.cached
    assert len(res.instructions) == len(plan) and res.warnings == []
    assert all(i.omitted for i, s in zip(res.instructions, plan) if s.action == "move")
    assert res.markdown.startswith("1. ") and res.usage.calls == 0
    again = await translate_ops.translate_plan(rt, ws, services=_no_llm())  # deterministic, nothing cached
    assert not again.cached and again.instructions == res.instructions
    assert translate_ops.STATE_KEY not in rt.store.get_state(ws).state
    md = translate_ops.instructions_markdown(rt, ws)
    assert f"plan {pid}" in md and res.instructions[0].text in md


async def test_ops_llm_when_configured_cached_per_plan_id(rt):
    ws, pid, plan = await _pddl_ws(rt, "blocksworld", 2)
    texts = [f"Step {i}: {s.action} " + " and ".join(s.args) + "." for i, s in enumerate(plan)]
    services, agents = _llm([_reply(texts), _reply(texts)])
    res = await translate_ops.translate_plan(rt, ws, services=services)
    assert res.source == "llm" and [i.text for i in res.instructions] == texts
    assert res.usage.calls == 1 and "translator" in res.usage.agents
    req = agents("translator").requests[0]
    assert "Goal (PDDL): (:goal" in req.messages[1].content and req.metadata["workspace"] == ws
    # repeated call (e.g. execute_plan): the cache, no second LLM call
    again = await translate_ops.translate_plan(rt, ws, services=services)
    assert again.cached and again.source == "llm" and agents.calls("translator") == 1
    # use_llm=False: the template, the LLM entry is kept for later calls
    tmpl = await translate_ops.translate_plan(rt, ws, use_llm=False, services=services)
    assert tmpl.source == "template" and agents.calls("translator") == 1
    assert (await translate_ops.translate_plan(rt, ws, services=services)).source == "llm"
    # a new plan id -> a new translation
    out = await planning_ops.solve(rt, workspace=ws)
    assert out.plan_id != pid
    fresh = await translate_ops.translate_plan(rt, ws, services=services)
    assert fresh.plan_id == out.plan_id and not fresh.cached and agents.calls("translator") == 2
    # the old plan stays addressable by id
    old = await translate_ops.translate_plan(rt, ws, plan_id=pid, services=services)
    assert old.cached and old.plan_id == pid


async def test_ops_bad_llm_never_fails_and_use_llm_without_backend_warns(rt):
    ws, _, _ = await _pddl_ws(rt, "blocksworld", 2)
    services, agents = _llm(["garbage", "more garbage"])
    res = await translate_ops.translate_plan(rt, ws, services=services)
    assert res.source == "template" and "rejected twice" in res.warnings[0] and agents.calls("translator") == 2
    assert res.usage.calls == 2
    ws2, _, _ = await _pddl_ws(rt, "blocksworld", 2)
    forced = await translate_ops.translate_plan(rt, ws2, use_llm=True, services=_no_llm())
    assert forced.source == "template" and "no LLM is configured" in forced.warnings[0]


async def test_ops_errors(rt):
    with pytest.raises(NotFound):
        await translate_ops.translate_plan(rt, "ws-aaaaaaaaaaaaaaaa", services=_no_llm())
    empty = rt.store.create()
    with pytest.raises(InvalidInput) as e:
        await translate_ops.translate_plan(rt, empty.id, services=_no_llm())
    assert "solve" in e.value.hint
    # a plan with no steps (p01's goal already holds) and an unsolved plan
    ws, _, plan = await _pddl_ws(rt, "blocksworld", 1)
    assert plan == []
    with pytest.raises(InvalidInput) as e:
        await translate_ops.translate_plan(rt, ws, services=_no_llm())
    assert "no steps" in e.value.message
    bad = rt.store.record_plan(ws, {"status": "unsolvable", "plan": []}, origin="pddl")
    with pytest.raises(InvalidInput) as e:
        await translate_ops.translate_plan(rt, ws, plan_id=bad, services=_no_llm())
    assert "unsolvable" in e.value.message and "solve" in e.value.hint
    with pytest.raises(NotFound):
        await translate_ops.translate_plan(rt, ws, plan_id=10**6, services=_no_llm())
    with pytest.raises(InvalidInput):
        await translate_ops.translate_plan(rt, ws, plan_id=0, services=_no_llm())


async def test_cache_is_bounded_and_a_too_large_translation_is_not_cached(rt, monkeypatch):
    ws, pid, plan = await _pddl_ws(rt, "blocksworld", 2)
    result = rt.store.plans(ws, limit=1)[0].result
    ids = [pid] + [rt.store.record_plan(ws, result, origin="pddl") for _ in range(translate_ops.MAX_CACHED + 1)]
    texts = [f"Do {s.action} with " + " and ".join(s.args) + "." for s in plan]
    services, agents = _llm([_reply(texts) for _ in range(len(ids) + 2)])
    for i in ids:
        await translate_ops.translate_plan(rt, ws, plan_id=i, services=services)
    cache = rt.store.get_state(ws).state[translate_ops.STATE_KEY]
    assert sorted(map(int, cache)) == ids[-translate_ops.MAX_CACHED:]
    assert agents.calls("translator") == len(ids)
    # the newest entries are kept within the byte budget
    monkeypatch.setattr(translate_ops, "CACHE_BUDGET_BYTES", 50)
    fresh = rt.store.record_plan(ws, result, origin="pddl")
    res = await translate_ops.translate_plan(rt, ws, services=services)
    assert res.plan_id == fresh and res.source == "llm" and "not cached" in res.warnings[-1]
    again = await translate_ops.translate_plan(rt, ws, services=services)
    assert not again.cached and agents.calls("translator") == len(ids) + 2


def test_kitchen_like_names_drop_doubled_particles():
    sig = parse_pddl_signatures("""(define (domain k) (:types item container agent location)
      (:action put_in :parameters (?i - item ?c - container)) (:action walk_to :parameters (?a - agent ?l - location))
      (:action walk-holding :parameters (?l - location ?i - item)) (:action switch_on :parameters (?c - container)))""")
    out = template_instructions(_steps(("put_in", ["salmon", "microwave"]), ("walk_to", ["robot", "fridge"]),
                                       ("walk-holding", ["table", "pie"]), ("switch_on", ["microwave"])), sig)
    assert [i.text for i in out] == ["Put salmon into container microwave.", "Agent robot: walk to location fridge.",
                                     "Walk holding pie to location table.", "Switch on container microwave."]


_NAME = st.from_regex(r"[a-z][a-z0-9]{0,6}(?:[-_][a-z0-9]{1,6}){0,3}", fullmatch=True)
_TYPES = st.sampled_from(["object", "position", "numb", "robot", "hand", "room", "container", "color", "level",
                          "crate", "tile", "int[0,5]", "ingredient", "place", "storearea", "hub"])


@hsettings(max_examples=150, deadline=None)
@given(action=_NAME, params=st.lists(st.tuples(_NAME, _TYPES, _NAME), max_size=6))
def test_template_property_every_kept_argument_is_in_the_sentence(action, params):
    sig = {action: [(n, t) for n, t, _ in params]}
    [ins] = template_instructions([PlanStep(index=0, action=action, args=[a for _, _, a in params])], sig)
    assert ins.text and ins.text[0].isupper() and ins.text.endswith(".")
    assert set(ins.omitted) <= set(ins.args)
    for (_n, t, a) in params:
        if not tr.is_internal(_n, t, a):
            assert _mentions(ins.text, a) or a in ins.text, (action, params, ins.text)


async def test_a_plan_of_an_older_model_is_translated_with_a_warning(rt):
    ws, pid, _ = await _pddl_ws(rt, "blocksworld", 2)
    rt.store.commit(ws, "problem_pddl", _problem("blocksworld", 3), author="client", reason="another problem")
    res = await translate_ops.translate_plan(rt, ws, services=_no_llm())
    assert res.plan_id == pid and "older model (problem_pddl v1 -> v2)" in res.warnings[0]
    assert "call solve" in res.warnings[0]
