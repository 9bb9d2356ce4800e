"""Plan mapping from a generated model's vocabulary to the ground truth (tapas_mcp.bench.mapping),
and the ground-truth PDDL -> UP code writer (tapas_mcp.bench.gt_code). No sandbox, no LLM."""

from __future__ import annotations

import pytest

from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.bench.mapping import (
    GroundTruthInfo,
    ground_truth_info,
    map_plan,
    name_tokens,
    normalise_name,
)
from tapas_mcp.planning.sandbox import check_code
from tapas_mcp.results import PlanStep

DOMAINS = ["barman", "blocksworld", "floortile", "grippers", "storage", "termes", "tyreworld"]


def steps(*texts: str) -> list[PlanStep]:
    out = []
    for i, t in enumerate(texts):
        name, *args = t.split()
        out.append(PlanStep(index=i, action=name, args=args))
    return out


def texts(mapping) -> list[str]:
    return [f"{s.action} {' '.join(s.args)}".strip() for s in mapping.steps]


BLOCKS = GroundTruthInfo(
    actions={"pickup": [["object"]], "putdown": [["object"]], "stack": [["object", "object"]],
             "unstack": [["object", "object"]]},
    objects={"b1": "object", "b2": "object", "b3": "object"}, parents={"object": None})

FLOOR = GroundTruthInfo(
    actions={"up": [["robot", "tile", "tile"]], "paint-up": [["robot", "tile", "tile", "color"]],
             "change-color": [["robot", "color", "color"]]},
    objects={"robot1": "robot", "tile_0-1": "tile", "tile_1-1": "tile", "white": "color", "black": "color"},
    parents={"robot": None, "tile": None, "color": None})


def test_names_normalised():
    assert normalise_name("Pick_Up") == normalise_name("pick-up") == normalise_name("pickup")
    assert name_tokens("fillShotGlass") == name_tokens("fill_shot_glass") == {"fill", "shot", "glass"}
    assert name_tokens("put_wheel_on_hub") == {"put", "wheel", "hub"}


def test_renamed_actions_and_objects_map_with_identity_first():
    got = map_plan(steps("Un_Stack B1 b3", "PUT-DOWN b1", "pick_up b3"), BLOCKS)
    assert got[0].ok
    assert texts(got[0]) == ["unstack b1 b3", "putdown b1", "pickup b3"]
    assert got[0].objects["B1"] == "b1"
    # untyped: the swapped order also type-checks, so it is the next candidate (identity first)
    assert texts(got[1]) == ["unstack b3 b1", "putdown b1", "pickup b3"]


def test_permuted_arguments_fitted_by_types():
    # the generated model puts the robot last: the only type-consistent order moves it first and
    # keeps the two tiles in their relative order (preferred over reversing them)
    got = map_plan(steps("move_up tile_1-1 tile_0-1 robot1", "paint_up tile_1_1 tile_0_1 robot1 white"), FLOOR)
    assert got[0].ok
    assert texts(got[0])[0] == "up robot1 tile_1-1 tile_0-1"
    assert texts(got[0])[1] == "paint-up robot1 tile_1-1 tile_0-1 white"
    assert got[0].actions["move_up"].name_match == "tokens"
    assert got[0].actions["paint_up"].name_match == "exact"
    assert all(texts(m)[0].startswith("up robot1") for m in got)  # never a non-robot first argument


def test_extra_argument_dropped_and_unique_constant_filled():
    gt = GroundTruthInfo(actions={"loosen": [["nut", "hub"]], "fetch": [["obj", "container"]]},
                         objects={"nuts1": "nut", "the-hub1": "hub", "wrench": "tool", "boot": "container"},
                         parents={"nut": "obj", "tool": "obj", "obj": None, "hub": None, "container": None})
    got = map_plan(steps("loosen wrench nuts1 the-hub1", "fetch wrench"), gt)
    assert got[0].ok, got[0].reason
    assert texts(got[0]) == ["loosen nuts1 the-hub1", "fetch wrench boot"]  # boot: the only container


def test_token_match_prefers_best_overlap():
    gt = GroundTruthInfo(actions={"fill-shot": [["shot", "ingredient"]], "refill-shot": [["shot", "ingredient"]]},
                         objects={"shot1": "shot", "gin": "ingredient"}, parents={"shot": None, "ingredient": None})
    got = map_plan(steps("fill_shot_glass shot1 gin"), gt)
    assert got[0].ok and texts(got[0]) == ["fill-shot shot1 gin"]


@pytest.mark.parametrize("plan, why", [
    (("teleport b1 b2",), "no ground-truth action matches 'teleport'"),
    (("pickup block7",), "match no ground-truth object: block7"),
    (("stack b1", "stack b1 b2"), "different numbers of arguments"),
])
def test_impossible_mapping_is_reported(plan, why):
    got = map_plan(steps(*plan), BLOCKS)
    assert len(got) == 1 and not got[0].ok
    assert why in got[0].reason


def test_types_that_never_fit_are_unmappable():
    # a paint step whose colour slot would get a tile in every order: no consistent mapping
    got = map_plan(steps("paint_up robot1 tile_1-1 tile_0-1 tile_0-1"), FLOOR)
    assert not got[0].ok and "fit no ground-truth signature" in got[0].reason


def test_empty_plan_maps_trivially():
    got = map_plan([], BLOCKS)
    assert got[0].ok and got[0].steps == []


def test_ground_truth_info_of_real_files(llmp_dir):
    st = ground_truth_info((llmp_dir / "storage" / "domain.pddl").read_text(),
                           (llmp_dir / "storage" / "problems" / "p01.pddl").read_text())
    assert set(st.actions) == {"lift", "drop", "move", "go-out", "go-in"}  # either-expanded names mapped back
    ty = ground_truth_info((llmp_dir / "tyreworld" / "domain.pddl").read_text(),
                           (llmp_dir / "tyreworld" / "problems" / "p01.pddl").read_text())
    assert ty.objects["wrench"] == "tool" and ty.is_a("tool", "obj")


@pytest.mark.parametrize("domain", DOMAINS)
def test_ground_truth_code_passes_the_gate(domain, llmp_dir):
    d = llmp_dir / domain
    code = ground_truth_code((d / "domain.pddl").read_text(), (d / "problems" / "p03.pddl").read_text(), name=domain)
    for stage, text in (("domain", code.domain), ("initial_state", code.initial_state), ("goal", code.goal)):
        assert check_code(text, stage) == [], (stage, text[:300])
    assert "problem.add_action(" in code.domain and "problem.add_goal(" in code.goal
    if domain == "tyreworld":  # constants live in the domain part, not again in the initial state
        assert "Object('wrench'" in code.domain and "Object('wrench'" not in code.initial_state
    if domain == "floortile":  # action costs kept
        assert "MinimizeActionCosts" in code.domain


def test_long_signatures_stay_cheap_and_identity_first():
    objs = {f"o{i}": "object" for i in range(9)}
    gt = GroundTruthInfo(actions={"big": [["object"] * 8]}, objects=objs, parents={"object": None})
    got = map_plan(steps("big o0 o1 o2 o3 o4 o5 o6 o7", "big o1 o2 o3 o4 o5 o6 o7 o8"), gt)
    assert got[0].ok and texts(got[0])[0] == "big o0 o1 o2 o3 o4 o5 o6 o7"
    typed = GroundTruthInfo(actions={"lift": [["hoist", "crate", "area", "area", "place"]]},
                            objects={"h": "hoist", "c": "crate", "a1": "area", "a2": "area", "p": "place"},
                            parents={"hoist": None, "crate": None, "area": None, "place": None})
    got = map_plan(steps("lift p a1 a2 c h"), typed)  # reversed: types force hoist, crate, place back
    assert texts(got[0]) == ["lift h c a1 a2 p"]
