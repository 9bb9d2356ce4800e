"""Step correspondence (tapas_mcp.planning.mapping.steps) and the judge (tapas_mcp.bench.judge): plans of
generated models whose actions have another shape than the ground truth's, on the real LLM+P
ground truth. The validator is the product's (in process here); no sandbox, no LLM."""

from __future__ import annotations

import asyncio
import itertools
import re

import pytest

from tapas_mcp.bench.judge import GroundTruth, judge_plan
from tapas_mcp.planning.mapping.steps import correspond, step_action_candidates
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.solver import solve_problem
from tapas_mcp.planning.validate import validate_against_pddl, validate_plan
from tapas_mcp.results import PlanStep
from tapas_mcp.vocab import normalise


def _gt(llmp_dir, domain: str, n: int) -> GroundTruth:
    d = llmp_dir / domain
    vd = d / "domain_validation.pddl"
    return GroundTruth((d / "domain.pddl").read_text(), (d / "problems" / f"p{n:02d}.pddl").read_text(),
                       vd.read_text() if vd.is_file() else None)


def _gt_plan(gt: GroundTruth) -> list[PlanStep]:
    parsed = load_pddl(gt.vdomain, gt.problem)
    res = solve_problem(parsed.problem, timeout_s=120, names=parsed.names)
    assert res.status == "solved", res.message
    return res.plan


def _steps(rows: list[list[str]]) -> list[PlanStep]:
    return [PlanStep(index=i, action=r[0], args=list(r[1:])) for i, r in enumerate(rows)]


def _judge(gt: GroundTruth, plan: list[PlanStep]) -> dict:
    async def validate(d, p, steps):
        return validate_against_pddl(d, p, steps)

    return asyncio.run(judge_plan(plan, gt, validate=validate))


def _texts(plan: list[PlanStep]) -> list[str]:
    return [s.text() for s in plan]


@pytest.fixture(scope="module")
def barman(llmp_dir):
    gt = _gt(llmp_dir, "barman", 1)
    return gt, _gt_plan(gt)


def test_missing_argument_filled_from_the_state(barman):
    gt, plan = barman
    # the generated clean_shot(shot, hand, hand) has no beverage: the state says which one was in the shot
    gen = _steps([[s.action.replace("-", "_"), *(s.args[:1] + s.args[2:] if s.action == "clean-shot" else s.args)]
                  for s in plan])
    got = _judge(gt, gen)
    assert got["category"] == "ok", got["reason"]
    assert got["method"] == "steps" and got["validation"]["valid"] is True
    assert got["mapped_plan"] == _texts(plan)
    cleans = [p for p in got["mapping"]["per_step"] if p["generated"].startswith("clean_shot")]
    assert cleans and all(list(p["filled"]) == ["b"] and not p["dropped"] for p in cleans)
    assert {p["filled"]["b"] for p in cleans} <= {o for o, t in gt.info.objects.items() if t == "ingredient"}


def test_same_typed_arguments_swapped_in_some_steps(barman):
    gt, plan = barman
    # a symmetric cocktail_part(c, i): every other shake names its two ingredients in the other order,
    # so no single argument order of shake is valid (the renaming by names fails validation)
    rows, flip = [], False
    for s in plan:
        args = list(s.args)
        if s.action == "shake":
            if flip:
                args[1], args[2] = args[2], args[1]
            flip = not flip
        rows.append([s.action, *args])
    gen = _steps(rows)
    assert sum(1 for s in plan if s.action == "shake") >= 2
    got = _judge(gt, gen)
    assert got["category"] == "ok", got["reason"]
    assert got["method"] == "steps" and got["mapping_candidates_tried"] >= 1
    assert got["mapped_plan"] == _texts(plan)
    # per_step lists the changed steps: exactly the shakes written the other way round
    shakes = [p for p in got["mapping"]["per_step"] if p["generated"].startswith("shake")]
    flipped = [i for i, s in enumerate(plan) if s.action == "shake"][1::2]
    assert [p["step"] for p in shakes] == flipped and all(p["reordered"] and not p["filled"] for p in shakes)


def test_one_generated_action_stands_for_three(llmp_dir):
    gt = _gt(llmp_dir, "termes", 1)
    plan = _gt_plan(gt)
    rows = []
    for s in plan:  # heights as an integer fluent: no numb arguments, one move for move/move-up/move-down
        pos = [a for a in s.args if a.startswith("pos-")]
        rows.append(["move" if s.action.startswith("move") else s.action.replace("-", "_"), *pos])
    got = _judge(gt, _steps(rows))
    assert got["category"] == "ok", got["reason"]
    assert got["method"] == "steps" and got["mapped_plan"] == _texts(plan)
    per = got["mapping"]["per_step"]
    moved = {p["ground_truth"].split("(")[0]: p["action_match"] for p in per if p["generated"].startswith("move")}
    assert moved == {"move": "exact", "move-up": "tokens", "move-down": "tokens"}
    assert all(set(p["filled"]) == {"hbefore", "hafter"} for p in per if p["generated"].startswith("place_block"))


def test_extra_argument_dropped(llmp_dir):
    gt = _gt(llmp_dir, "grippers", 2)
    plan = _gt_plan(gt)
    rows = []
    for s in plan:
        if s.action == "move":  # the generated move also names the robot's left gripper: no place for it
            rows.append(["move_robot", *s.args, s.args[0].replace("robot", "lgripper")])
        else:  # pick/drop without the gripper: filled from the state
            rows.append([s.action, *s.args[:3]])
    got = _judge(gt, _steps(rows))
    assert got["category"] == "ok", got["reason"]
    assert got["method"] == "steps" and got["mapped_plan"] == _texts(plan)
    per = got["mapping"]["per_step"]
    assert all(p["dropped"] == [p["generated"].split(", ")[-1].rstrip(")")] for p in per
               if p["generated"].startswith("move_robot"))
    assert all(list(p["filled"]) == ["g"] for p in per if not p["generated"].startswith("move_robot"))


def test_bounds_report_budget_and_unknown_objects_unmappable(barman):
    gt, plan = barman
    gen = _steps([[s.action, *s.args] for s in plan])
    assert correspond(gt.model(), gen, {a: a for s in gen for a in s.args}, nodes=3).verdict == "budget"
    got = _judge(gt, _steps([["grasp", "left", "mystery_glass"]]))
    assert got["category"] == "unmappable" and "mystery_glass" in got["reason"]


def test_action_candidates_names_then_tokens_then_structure():
    gt = ["move", "move-up", "move-down", "place-block"]
    assert step_action_candidates("Move", gt) == [("move", "exact"), ("move-down", "tokens"), ("move-up", "tokens")]
    assert step_action_candidates("go", gt) == [(g, "structure") for g in sorted(gt)]


# ------------------------------------------------------------------------------------ brute force


def _completions(gen: PlanStep, gt: GroundTruth) -> list[str]:
    """Every ground-truth step the rules let ``gen`` stand for (written independently of the
    search): actions by name (else all), the step's objects in any type-fitting order placing
    the most of them, every object of a fitting type in the parameters left over."""
    info = gt.info
    names = [g for g in info.actions if normalise(g) == normalise(gen.action)] or list(info.actions)
    placements = []  # (action, types, order) for every assignment, with how many objects it places
    for g in names:
        for types in info.actions[g]:
            n, m = len(types), len(gen.args)
            for k in range(min(m, n), -1, -1):
                for args in itertools.permutations(range(m), k):
                    for slots in itertools.permutations(range(n), k):
                        if all(info.fits(gen.args[a], types[j]) for a, j in zip(args, slots)):
                            order: list[int | None] = [None] * n
                            for a, j in zip(args, slots):
                                order[j] = a
                            placements.append((k, g, tuple(types), tuple(order)))
    most = max(p[0] for p in placements)
    out = []
    for k, g, types, order in set(placements):
        if k < most:  # the rule: only the actions and orders placing the most of the step's objects
            continue
        pools = [[gen.args[x]] if x is not None else [o for o in info.objects if info.fits(o, types[j])]
                 for j, x in enumerate(order)]
        out += [f"{g}({', '.join(c)})" for c in itertools.product(*pools)]
    return sorted(set(out))


def _valid_completions(gen: list[PlanStep], gt: GroundTruth) -> set[tuple[str, ...]]:
    """Every completion validated by the validator (a prefix it reports failing skips the plans
    that share it: the validator's own verdict, not a shortcut of ours)."""
    parsed = load_pddl(gt.vdomain, gt.problem)
    options = [_completions(s, gt) for s in gen]
    dead: set[tuple[str, ...]] = set()
    valid = set()
    for combo in itertools.product(*options):
        if any(combo[:k] in dead for k in range(1, len(combo) + 1)):
            continue
        steps = [PlanStep(index=i, action=t.split("(")[0], args=re.findall(r"[\w-]+", t.split("(", 1)[1]))
                 for i, t in enumerate(combo)]
        v = validate_plan(parsed.problem, steps, names=parsed.names)
        if v.valid:
            valid.add(combo)
        elif v.failed_step is not None:
            dead.add(combo[: v.failed_step + 1])
    return valid


@pytest.mark.parametrize("rows", [
    # the ground truth's plan with the second arguments left out, and pickup named grab (structure)
    [["unstack", "b1"], ["putdown", "b1"], ["unstack", "b3"], ["stack", "b3"], ["grab", "b2"], ["stack", "b2"]],
    # invalid under every completion: b2 is put down at the end, not stacked
    [["unstack", "b1"], ["putdown", "b1"], ["unstack", "b3"], ["stack", "b3"], ["grab", "b2"], ["putdown", "b2"]],
    # invalid: the last two steps swapped
    [["unstack", "b1"], ["putdown", "b1"], ["unstack", "b3"], ["stack", "b3"], ["stack", "b2"], ["grab", "b2"]],
    # invalid: b3 is stacked before it is free
    [["unstack", "b1"], ["stack", "b3"], ["putdown", "b1"], ["unstack", "b3"], ["grab", "b2"], ["stack", "b2"]],
])
def test_brute_force_judge_accepts_exactly_when_some_completion_is_valid(llmp_dir, rows):
    gt = _gt(llmp_dir, "blocksworld", 2)
    gen = _steps(rows)
    valid = _valid_completions(gen, gt)
    got = _judge(gt, gen)
    if valid:
        assert got["category"] == "ok", got["reason"]
        assert tuple(got["mapped_plan"]) in valid
    else:
        assert got["category"] == "invalid_plan", got
        assert got["steps"]["verdict"] == "invalid_plan"  # the search was complete: not a budget
    assert (rows == [["unstack", "b1"], ["putdown", "b1"], ["unstack", "b3"], ["stack", "b3"], ["grab", "b2"],
                     ["stack", "b2"]]) == bool(valid)


def test_measure_judges_the_reshaped_cases(llmp_dir):
    import io

    from tapas_mcp.bench.mapping import measure_steps

    buf = io.StringIO()
    rows = measure_steps(str(llmp_dir), repeat=1, out=buf)
    got = {(r["domain"], r["variant"]): (r["verdict"], r["method"]) for r in rows}
    assert got == {("barman", "reshaped"): ("ok", "steps"), ("barman", "swapped"): ("ok", "steps"),
                   ("barman", "invalid"): ("invalid_plan", "steps"), ("termes", "reshaped"): ("ok", "steps"),
                   ("termes", "invalid"): ("invalid_plan", "steps")}
    assert {r["steps"] for r in rows if r["variant"] == "reshaped"} == {81, 108}
    assert all(r["nodes"] >= r["steps"] // 2 for r in rows)
    assert "p95" in buf.getvalue() and "target <= 2000 ms" in buf.getvalue()
