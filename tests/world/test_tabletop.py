"""Tabletop world: towers built physically and checked from geometry; every error code reachable."""

from __future__ import annotations

import numpy as np
import pytest

from tests.world.conftest import run

W = "tabletop"


def _objs(state):
    return {o.name: o for o in state.objects}


def _assert_tower(state, order_bottom_up):
    """Geometry, not just facts: stacked centres aligned and each one block higher, upright."""
    objs = _objs(state)
    for lower, upper in zip(order_bottom_up, order_bottom_up[1:]):
        a, b = np.array(objs[lower].position), np.array(objs[upper].position)
        assert np.linalg.norm(a[:2] - b[:2]) < 0.015, (lower, upper, a, b)
        expect = (objs[lower].size[2] + objs[upper].size[2]) / 2
        assert abs((b[2] - a[2]) - expect) < 0.008, (lower, upper, b[2] - a[2], expect)
    for name in order_bottom_up:
        assert objs[name].tilt_rad < 0.05
    assert abs(objs[order_bottom_up[0]].position[2] - objs[order_bottom_up[0]].size[2] / 2) < 0.006


def test_size_ordered_tower(wm):
    state, _ = wm.reset(W, "sizes", 0)
    sizes = {o.name: o.extra["edge_m"] for o in state.objects}
    order = sorted(sizes, key=lambda n: -sizes[n])  # largest at the bottom
    assert order == ["blue", "green", "red"]
    run(wm, W, [("pick", {"block": "green"}), ("place", {"block": "green", "on": "blue"}),
                ("pick", ["red"]), ("stack", ["red", "green"]), ("home", [])])
    state, png = wm.state(W, image=True)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"(on green blue)", "(on red green)", "(on-table blue)", "(clear red)", "(handempty)"} <= set(state.facts)
    _assert_tower(state, order)


def test_colour_tower(wm):
    wm.reset(W, "colours", 3)
    order = ["yellow", "blue", "green", "red"]
    steps = []
    for lower, upper in zip(order, order[1:]):
        steps += [("pick", [upper]), ("place", [upper, lower])]
    last = run(wm, W, steps)
    assert last.side_effects == []
    state, _ = wm.state(W)
    assert {"(on blue yellow)", "(on green blue)", "(on red green)", "(on-table yellow)"} <= set(state.facts)
    _assert_tower(state, order)


def test_unstack_and_put_down(wm):
    wm.reset(W, "stacked", 0)
    res = run(wm, W, [("unstack", {"block": "red", "below": "green"}), ("put_down", ["red"])])
    assert "(on-table red)" in res.facts and "(clear green)" in res.facts
    assert res.metrics.sim_steps > 0 and res.metrics.ik_calls > 0


# (scenario, prelude, skill, args, expected error code)
ERROR_CASES = [
    ("three_blocks", [], "pick", {}, "bad_args"),
    ("three_blocks", [], "pick", {"block": "red", "colour": "x"}, "bad_args"),
    ("three_blocks", [("pick", ["red"])], "place", ["red", "red"], "bad_args"),
    ("three_blocks", [], "pick", ["purple"], "unknown_object"),
    ("three_blocks", [], "fly", [], "unknown_skill"),
    ("stacked", [], "pick", ["green"], "not_clear"),
    ("stacked", [("pick", ["yellow"])], "place", ["yellow", "green"], "not_clear"),
    ("three_blocks", [], "place", ["red", "green"], "not_holding"),
    ("three_blocks", [("pick", ["red"])], "pick", ["green"], "hand_full"),
    ("stacked", [], "unstack", ["red", "blue"], "not_on"),
    ("hard", [], "pick", ["far"], "unreachable"),
    ("hard", [], "pick", ["crate"], "grasp_failed"),
    ("hard", [("pick", ["red"])], "place", ["red", "ball"], "place_unstable"),
    ("cramped", [], "pick", ["black"], "collision"),
]


@pytest.mark.parametrize("scenario,prelude,skill,args,code", ERROR_CASES,
                         ids=[f"{c[4]}-{c[2]}" for c in ERROR_CASES])
def test_error_codes(wm, scenario, prelude, skill, args, code):
    wm.reset(W, scenario, 0)
    run(wm, W, prelude)
    res, _ = wm.execute(W, skill, args)
    assert not res.success
    assert res.error == code, (res.error, res.observation)
    assert res.observation and res.facts


def test_no_space(wm):
    blocks = [{"name": "red", "x": 0.3, "y": 0.0}]
    k = 0
    for x in (0.35, 0.45, 0.55, 0.65):
        for y in (-0.36, -0.24, -0.12, 0.0, 0.12, 0.24, 0.36):
            if (x, y) != (0.35, 0.0):
                blocks.append({"name": f"f{k}", "color": "grey", "x": x, "y": y})
                k += 1
    wm.reset(W, "custom", 0, options={"blocks": blocks})
    run(wm, W, [("pick", ["red"])])
    res, _ = wm.execute(W, "put_down", ["red"])
    assert res.error == "no_space", res.observation


def test_place_unstable_reports_side_effects(wm):
    wm.reset(W, "hard", 0)
    run(wm, W, [("pick", ["red"])])
    res, _ = wm.execute(W, "place", ["red", "ball"])
    assert res.error == "place_unstable"
    assert "ball" in {s.object for s in res.side_effects}
    assert "(on red ball)" not in res.facts


def test_determinism_same_seed_same_facts(wm):
    def episode():
        wm.reset(W, "three_blocks", 7)
        run(wm, W, [("pick", ["red"]), ("place", ["red", "blue"]), ("pick", ["green"]), ("place", ["green", "red"])])
        state, _ = wm.state(W)
        return state.facts, [o.position for o in state.objects], state.sim_steps

    a, b = episode(), episode()
    assert a == b
    # and in a fresh world process
    from tapas_mcp.world import WorldManager

    fresh = WorldManager(quiet=True)
    try:
        fresh.reset(W, "three_blocks", 7)
        run(fresh, W, [("pick", ["red"]), ("place", ["red", "blue"]), ("pick", ["green"]), ("place", ["green", "red"])])
        state, _ = fresh.state(W)
        assert (state.facts, [o.position for o in state.objects], state.sim_steps) == a
    finally:
        fresh.close()
    # a different seed is a different episode (block positions differ)
    s1, _ = wm.reset(W, "three_blocks", 8)
    assert [o.position for o in s1.objects] != a[1]


def test_list_skills_and_library():
    from tapas_mcp.world.skills import check_library
    import tapas_mcp.world.tabletop  # noqa: F401  (registers the functions)

    assert check_library("tabletop") == []


def test_knocked_over_tower_shows_in_facts(wm):
    wm.reset(W, "stacked", 0)
    before = set(wm.facts(W))
    assert {"(on red green)", "(on green blue)"} <= before
    state = wm.disturb(W, "green", [0.0, 1.5, 0.0], steps=480)
    assert "(on red green)" not in state.facts or "(on green blue)" not in state.facts


def test_custom_scenario_is_validated(wm):
    from tapas_mcp.world import WorldError

    with pytest.raises(WorldError) as ei:
        wm.reset(W, "custom", 0, options={"blocks": [{"name": "a", "on": "zzz"}]})
    assert ei.value.code == "bad_args"
    state, _ = wm.reset(W, "custom", 0, options={"blocks": [{"name": "A", "color": "pink", "size": 0.045},
                                                          {"name": "b", "on": "a"}]})
    assert "(on b a)" in state.facts and "(on-table a)" in state.facts


def test_place_next_to_a_tower_is_a_predicted_collision(wm):
    blocks = [{"name": "red", "x": 0.45, "y": 0.25}, {"name": "b", "x": 0.5, "y": 0.0},
              {"name": "c", "x": 0.5, "y": 0.057}, {"name": "d", "on": "c"}]
    wm.reset(W, "custom", 0, options={"blocks": blocks})
    run(wm, W, [("pick", ["red"])])
    res, _ = wm.execute(W, "place", ["red", "b"])
    assert res.error == "collision" and res.side_effects == []
    assert "(holding red)" in res.facts  # nothing happened: the block is still in the hand
    res = run(wm, W, [("put_down", ["red"])])
    assert "(on-table red)" in res.facts
