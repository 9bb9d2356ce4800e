"""``tapas-mcp bench flaws``: the planted flaws reach the intent checker's input (mechanics, scripted).

The criterion can fail: without the trajectory (a simulation with no steps) or on a step the flaw is
not in, the same check says "not visible"."""

from __future__ import annotations

import dataclasses

import pytest

from tapas_mcp.agents.intent import MAX_PLAN_LINES, Simulation
from tapas_mcp.bench import BENCHMARKS, flaws

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def test_every_planted_flaw_is_visible_in_the_checkers_input():
    out = await flaws.run()
    assert {r["flaw"] for r in out["records"]} == {"barman_kept_used", "door_never_closes", "counter_never_decreases",
                                                   "barman_kept_used_late"}
    assert (out["visible"], out["planted"], out["recall"]) == (4, 4, 1.0), out["records"]
    by = {r["flaw"]: r for r in out["records"]}
    # the flawed steps as simulated: the kept `used`, the kept `open`, the height that stays
    assert (by["barman_kept_used"]["action"], by["barman_kept_used"]["changes"]) == ("clean-shot(shot1, gin)",
                                                                                    "adds clean(shot1)")
    assert by["door_never_closes"]["changes"] == "adds closed(fridge)"
    assert by["counter_never_decreases"]["changes"] == "adds holding-block; deletes hand-empty"
    late = by["barman_kept_used_late"]
    assert late["step"] > MAX_PLAN_LINES and late["plan_length"] == 234 and late["visible"]
    assert "bench llmp" in out["note"] and BENCHMARKS["flaws"][0] == "tapas_mcp.bench.flaws"


async def test_the_criterion_fails_without_the_trajectory_or_on_another_step():
    flaw = flaws.FLAWS[0]
    prompt, sim = await flaws.checker_input(flaw)
    assert flaws.visible(flaw, prompt, sim)["visible"]
    no_steps = flaws.visible(flaw, prompt.replace("   adds clean(shot1)\n", ""), sim)
    assert not no_steps["visible"] and no_steps["step_named"] and not no_steps["changes_shown"]
    assert not flaws.visible(flaw, prompt, Simulation(final=sim.final))["visible"]
    wrong = flaws.visible(dataclasses.replace(flaw, witness=["used(shot1, rum)"]), prompt, sim)
    assert not wrong["visible"] and wrong["witness_missing"] == ["used(shot1, rum)"]


def test_main_prints_recall_and_where_the_real_model_figure_comes_from(capsys, tmp_path):
    assert flaws.main(["--json", str(tmp_path / "flaws.json")]) == 0
    out = capsys.readouterr().out
    assert "recall (flawed step visible in the checker input): 4/4 = 100%" in out
    assert "tapas-mcp bench llmp" in out and (tmp_path / "flaws.json").exists()
