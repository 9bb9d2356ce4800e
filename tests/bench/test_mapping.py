"""Plan mapping from a generated model's vocabulary to the ground truth (tapas_mcp.planning.mapping),
and the ground-truth PDDL -> UP code writer (tapas_mcp.bench.gt_code). No sandbox, no LLM."""

from __future__ import annotations

import pytest

from tapas_mcp.bench.gt_code import ground_truth_code
from tapas_mcp.planning.mapping.facts import facts_from_pddl, ground_truth_info
from tapas_mcp.planning.mapping.info import GroundTruthInfo, ProblemFacts
from tapas_mcp.planning.mapping.names import words
from tapas_mcp.planning.mapping.plans import map_plan
from tapas_mcp.planning.sandbox import check_code
from tapas_mcp.results import PlanStep
from tapas_mcp.vocab import normalise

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
    assert normalise("Pick_Up") == normalise("pick-up") == normalise("pickup")
    assert words("fillShotGlass") == words("fill_shot_glass") == {"fill", "shot", "glass"}
    assert words("put_wheel_on_hub") == {"put", "wheel", "hub"}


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


# ------------------------------------------------------------------------------------ structural mapping


def _gt_files(llmp_dir, domain: str, n: int) -> tuple[str, str]:
    d = llmp_dir / domain
    return (d / "domain.pddl").read_text(), (d / "problems" / f"p{n:02d}.pddl").read_text()


TYRE_GEN = """(define (problem t1) (:domain tyreworld)
(:objects wrench jack pump - tool hub1 - hub nut1 - nut boot - container flat1 intact1 - wheel)
(:init (in jack boot) (in pump boot) (in wrench boot) (unlocked boot) (closed boot) (intact intact1)
 (in intact1 boot) (not-inflated intact1) (on flat1 hub1) (on-ground hub1) (tight nut1 hub1) (fastened hub1))
(:goal (and (on intact1 hub1) (inflated intact1) (tight nut1 hub1) (in flat1 boot) (in wrench boot) (closed boot))))"""
TYRE_PLAN = ("open boot", "fetch wrench boot", "fetch jack boot", "loosen nut1 hub1", "jack-up hub1", "undo nut1 hub1",
             "remove-wheel flat1 hub1", "put-away flat1 boot", "fetch intact1 boot", "put-on-wheel intact1 hub1")


def _validate(domain: str, problem: str, plan):
    from tapas_mcp.planning.pddl_io import load_pddl
    from tapas_mcp.planning.validate import validate_plan

    parsed = load_pddl(domain, problem)
    return validate_plan(parsed.problem, plan, names=parsed.names)


def _valid(domain: str, problem: str, plan) -> bool:
    return bool(_validate(domain, problem, plan).valid)


def test_unnamed_objects_are_mapped_by_their_facts(llmp_dir):
    dom, prob = _gt_files(llmp_dir, "tyreworld", 1)
    gt = ground_truth_info(dom, prob)
    got = map_plan(steps(*TYRE_PLAN), gt)  # names only: the model's own names match nothing
    assert not got[0].ok and "flat1" in got[0].reason and "by structure" in got[0].reason
    got = map_plan(steps(*TYRE_PLAN), gt, generated=facts_from_pddl(dom, TYRE_GEN))
    m = got[0]
    assert m.ok, m.reason
    assert m.objects["flat1"] == "w1" and m.objects["intact1"] == "r1"  # the wheel on the hub / the one in the boot
    assert m.objects["hub1"] == "the-hub1" and m.objects["nut1"] == "nuts1" and m.objects["boot"] == "boot"
    d = m.describe()
    assert d["method"] == "structure" and d["facts_matched"] == "18/18"
    assert d["objects_why"]["boot"] == "name" and d["objects_why"]["flat1"].startswith("structure: 2/2")
    assert texts(m)[6] == "remove-wheel w1 the-hub1"


def test_renamed_predicates_with_reversed_arguments_are_inferred(llmp_dir):
    dom, prob = _gt_files(llmp_dir, "tyreworld", 1)
    gen = facts_from_pddl(dom, TYRE_GEN)
    gen.init = [[f"is_{a[0]}", *a[1:][::-1]] for a in gen.init]
    gen.goal = [[f"is_{a[0]}", *a[1:][::-1]] for a in gen.goal]
    m = map_plan(steps(*TYRE_PLAN), ground_truth_info(dom, prob), generated=gen)[0]
    assert m.ok and m.objects["flat1"] == "w1" and m.objects["intact1"] == "r1"
    assert m.predicates["is_on"] == "on(1,0)" and m.facts_matched == "18/18"


def test_nine_identical_hubs_map_consistently_and_validate(llmp_dir):
    dom, prob = _gt_files(llmp_dir, "tyreworld", 9)
    gt = ground_truth_info(dom, prob)
    rename = {o: f"x_{o.replace('the-', '').replace('nuts', 'nut')}_{i}" for i, o in enumerate(sorted(gt.objects))
              if o not in ("wrench", "jack", "pump", "boot")}
    gen = gt.facts.model_copy(deep=True)
    gen.objects = {rename.get(o, o): t for o, t in gen.objects.items()}
    gen.init = [[a[0], *(rename.get(x, x) for x in a[1:])] for a in gen.init]
    gen.goal = [[a[0], *(rename.get(x, x) for x in a[1:])] for a in gen.goal]
    plan = ["open boot", "fetch wrench boot", "fetch jack boot"]
    for k in range(1, 10):
        h, nut = rename[f"the-hub{k}"], rename[f"nuts{k}"]
        plan += [f"loosen {nut} {h}"]
    m = map_plan(steps(*plan), gt, generated=gen)[0]
    assert m.ok and m.facts_matched == f"{len(gen.init) + len(gen.goal)}/{len(gen.init) + len(gen.goal)}"
    # each nut goes with its own hub (the facts say which nut is tight on which hub)
    assert all(("tight", m.objects[rename[f"nuts{k}"]], m.objects[rename[f"the-hub{k}"]]) ==
               ("tight", f"nuts{m.objects[rename[f'the-hub{k}']][-1]}", m.objects[rename[f"the-hub{k}"]])
               for k in range(1, 10))
    v = _validate(dom, prob, m.steps)  # a plan prefix: every step applicable, the goal not reached yet
    assert v.failed_step is None and v.unsatisfied_goals


def test_singleton_of_a_type_the_ground_truth_lacks_is_dropped():
    gt = GroundTruthInfo(actions={"move": [["place", "place"]], "take": [["sample", "place"]]},
                         objects={"a": "place", "b": "place", "s1": "sample"}, parents={"place": None, "sample": None},
                         facts=ProblemFacts(objects={"a": "place", "b": "place", "s1": "sample"},
                                            init=[["at-sample", "s1", "b"], ["link", "a", "b"]], goal=[["have", "s1"]]))
    gen = ProblemFacts(objects={"rover1": "rover", "a": "place", "b": "place", "s1": "sample"},
                       init=[["at", "rover1", "a"], ["at-sample", "s1", "b"], ["link", "a", "b"]],
                       goal=[["have", "rover1", "s1"]])
    m = map_plan(steps("move rover1 a b", "take rover1 s1 b"), gt, generated=gen)[0]
    assert m.ok, m.reason
    assert texts(m) == ["move a b", "take s1 b"]
    assert "rover1" in m.dropped and "'rover'" in m.dropped["rover1"]
    assert m.describe()["dropped"] == m.dropped
    # two rovers are not a singleton: nothing is dropped, the plan is unmappable
    gen.objects["rover2"] = "rover"
    assert not map_plan(steps("move rover1 a b", "take rover1 s1 b"), gt, generated=gen)[0].ok


def test_a_plan_invalid_under_every_assignment_is_never_accepted(llmp_dir):
    """Brute force on tyreworld p01: every type-consistent injective assignment of the four unnamed
    objects leaves this plan invalid (the wheel is put on before the old one comes off), and every
    candidate the mapper proposes is one of them: invalid in the ground truth."""
    from itertools import permutations

    dom, prob = _gt_files(llmp_dir, "tyreworld", 1)
    gt = ground_truth_info(dom, prob)
    bad = [t for t in TYRE_PLAN if not t.startswith(("remove-wheel", "put-away flat1"))]
    plan = steps(*bad)
    wheels, hubs, nuts = ["r1", "w1"], ["the-hub1"], ["nuts1"]
    for w in permutations(wheels):
        sub = {"flat1": w[0], "intact1": w[1], "hub1": hubs[0], "nut1": nuts[0]}
        renamed = [PlanStep(index=s.index, action=s.action, args=[sub.get(a, a) for a in s.args]) for s in plan]
        assert not _valid(dom, prob, renamed)
    cands = map_plan(plan, gt, generated=facts_from_pddl(dom, TYRE_GEN))
    assert cands and all(c.ok for c in cands)
    assert not any(_valid(dom, prob, c.steps) for c in cands)


def test_no_fitting_object_left_is_unmappable_with_the_reason():
    gt = GroundTruthInfo(actions={"go": [["room"]]}, objects={"r1": "room"}, parents={"room": None},
                         facts=ProblemFacts(objects={"r1": "room"}, init=[["at", "r1"]]))
    gen = ProblemFacts(objects={"kitchen": "room", "hall": "room"}, init=[["at", "kitchen"]])
    m = map_plan(steps("go kitchen", "go hall"), gt, generated=gen)[0]
    assert not m.ok and "no injective assignment: 2 unnamed object(s) (hall, kitchen)" in m.reason
    gen.objects["hall"] = "corridor"  # a type of its own, one object: dropped; kitchen -> r1
    m = map_plan(steps("go kitchen", "go hall"), gt, generated=gen)[0]
    assert not m.ok and "different numbers of arguments" in m.reason  # "go" with 1 and then 0 arguments


def test_facts_from_pddl_reads_objects_init_and_positive_goal():
    dom = "(define (domain d) (:types block - object) (:constants t - block) (:predicates (on ?x ?y - block) (clear ?x)))"
    prob = """(define (problem p) (:domain d) (:objects a b - block) ; comment (on b a)
      (:init (on a b) (clear a) (= (height a) 3) (not (clear b)))
      (:goal (and (on b a) (not (on a b)) (or (clear a) (clear b)))))"""
    f = facts_from_pddl(dom, prob)
    assert f.objects == {"t": "block", "a": "block", "b": "block"} and f.parents["block"] == "object"
    assert f.predicates["on"] == ["block", "block"] and f.predicates["clear"] == ["object"]
    assert f.init == [["on", "a", "b"], ["clear", "a"], ["height", "a"]]
    assert f.goal == [["on", "b", "a"]]


def test_mapping_speed_bench_prints_the_target(llmp_dir, capsys):
    from tapas_mcp.bench.mapping import measure

    rows = measure(str(llmp_dir), min_objects=80)
    assert rows and all(r["ok"] and r["objects"] >= 80 for r in rows)
    assert "target <= 1000 ms" in capsys.readouterr().out
