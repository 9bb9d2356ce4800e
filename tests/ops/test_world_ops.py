"""ops.world_ops: the world tools' operations over a WorldManager (no MCP; ``wm`` in tests/conftest.py)."""

from __future__ import annotations

import pytest

from tapas_mcp.ops import world_ops
from tapas_mcp.world.manager import WorldError
from tapas_mcp.world.models import ERROR_CODES


def test_reset_execute_state_and_skills(wm):
    state, png = world_ops.reset_world(wm, "tabletop", "sizes", 0)
    assert png is None and "(on-table red)" in state.facts

    res, png = world_ops.execute_skill(wm, "tabletop", "pick", {"block": "red"}, image=True)
    assert res.success and png.startswith(b"\x89PNG")
    res, _ = world_ops.execute_skill(wm, "tabletop", "pick", ["green"])
    assert not res.success and res.error == "hand_full"  # a failed skill is a result, not an error
    state, _ = world_ops.get_world_state(wm, "tabletop")
    assert "(holding red)" in state.facts

    lib, png = world_ops.list_skills(wm, "kitchen")
    assert png is None and lib.world == "kitchen" and "walk_to" in {s.name for s in lib.skills}
    assert lib.error_codes == ERROR_CODES and lib.scenarios


def test_custom_blocks_reach_the_world_and_bad_input_raises(wm):
    state, _ = world_ops.reset_world(wm, "tabletop", "custom", 3, blocks=[{"name": "red", "x": 0.3, "y": 0.0}])
    assert (state.scenario, state.seed, [o.name for o in state.objects]) == ("custom", 3, ["red"])
    assert "(on-table red)" in state.facts
    with pytest.raises(WorldError) as err:
        world_ops.reset_world(wm, "kitchen", "moon")
    assert err.value.code == "bad_args"
