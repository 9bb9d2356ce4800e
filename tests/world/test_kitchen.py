"""Kitchen world: the paper's task (pie on the table; salmon heated and on the table) and wrong steps."""

from __future__ import annotations

import pytest

from tests.world.conftest import run

W = "kitchen"

PAPER_PLAN = [
    ("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["pie"]), ("walk_to", ["table"]),
    ("put_on", ["pie", "table"]), ("walk_to", ["fridge"]), ("grab", ["salmon"]), ("close", ["fridge"]),
    ("walk_to", ["microwave"]), ("open", ["microwave"]), ("put_in", ["salmon", "microwave"]),
    ("close", ["microwave"]), ("switch_on", ["microwave"]), ("wait", {"seconds": 5}), ("switch_off", ["microwave"]),
    ("open", ["microwave"]), ("grab", ["salmon"]), ("walk_to", ["table"]), ("put_on", ["salmon", "table"]),
]


def test_paper_plan_constant_matches():
    from tapas_mcp.world import PAPER_TASK_PLAN

    assert [(s, list(a.values()) if isinstance(a, dict) else a) for s, a in PAPER_PLAN] == PAPER_TASK_PLAN


def test_paper_task(wm):
    state, _ = wm.reset(W, "default", 0)
    assert {"(inside salmon fridge)", "(inside pie fridge)", "(closed fridge)", "(closed microwave)"} <= set(state.facts)
    res = run(wm, W, PAPER_PLAN)
    facts = set(res.facts)
    assert {"(on pie table)", "(on salmon table)", "(heated salmon)", "(handempty)", "(closed fridge)"} <= facts
    assert "(heated pie)" not in facts
    state, png = wm.state(W, image=True)
    assert png.startswith(b"\x89PNG")
    salmon = next(o for o in state.objects if o.name == "salmon")
    assert salmon.extra["heat_s"] >= 5.0 and salmon.position[2] > 0.75


def test_heating_needs_a_closed_running_microwave(wm):
    wm.reset(W, "default", 0)
    run(wm, W, [("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["salmon"]), ("walk_to", ["microwave"]),
                ("open", ["microwave"]), ("put_in", ["salmon", "microwave"]), ("switch_on", ["microwave"]),
                ("wait", [6])])
    assert "(heated salmon)" not in wm.facts(W)  # door open: no heating
    run(wm, W, [("close", ["microwave"]), ("switch_off", ["microwave"]), ("wait", [6])])
    assert "(heated salmon)" not in wm.facts(W)  # closed but off
    run(wm, W, [("switch_on", ["microwave"]), ("wait", [3])])
    assert "(heated salmon)" not in wm.facts(W)  # 3 s is not enough
    run(wm, W, [("wait", [2])])
    assert "(heated salmon)" in wm.facts(W)  # 5 s in total


WRONG = [
    ([("walk_to", ["fridge"])], "grab", ["pie"], "container_closed"),
    ([], "open", ["fridge"], "not_near"),
    ([("walk_to", ["fridge"]), ("open", ["fridge"])], "open", ["fridge"], "already_open"),
    ([("walk_to", ["fridge"])], "close", ["fridge"], "already_closed"),
    ([("walk_to", ["fridge"]), ("open", ["fridge"])], "put_in", ["pie", "fridge"], "not_holding"),
    ([("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["pie"])], "grab", ["salmon"], "hand_full"),
    ([("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["pie"])], "put_on", ["pie", "table"], "not_near"),
    ([("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["pie"]), ("walk_to", ["microwave"])],
     "put_in", ["pie", "microwave"], "container_closed"),
    ([], "switch_on", ["fridge"], "unknown_object"),
    ([], "wait", [500], "bad_args"),
    ([], "grab", ["fish"], "unknown_object"),
]


@pytest.mark.parametrize("prelude,skill,args,code", WRONG, ids=[f"{w[3]}-{w[1]}" for w in WRONG])
def test_wrong_step_fails_with_a_clear_code(wm, prelude, skill, args, code):
    wm.reset(W, "default", 0)
    run(wm, W, prelude)
    res, _ = wm.execute(W, skill, args)
    assert not res.success and res.error == code, (res.error, res.observation)
    assert res.observation


def test_kitchen_determinism(wm):
    def episode():
        wm.reset(W, "default", 4)
        run(wm, W, PAPER_PLAN[:5])
        state, _ = wm.state(W)
        return state.facts, [o.position for o in state.objects]

    assert episode() == episode()


def test_kitchen_library():
    import tapas_mcp.world.kitchen  # noqa: F401
    from tapas_mcp.world.skills import check_library

    assert check_library("kitchen") == []


def test_virtualhome_style_names(wm):
    wm.reset(W, "default", 0)
    res = run(wm, W, [("walk_to", ["Fridge_305"]), ("open", ["fridge_305"]), ("grab", ["pie_12"]),
                      ("walk_to", ["kitchentable"]), ("put_on", {"item": "pie", "surface": "kitchen table"})])
    assert "(on pie table)" in res.facts
