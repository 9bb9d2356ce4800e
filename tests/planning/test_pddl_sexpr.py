"""The one s-expression reader (tapas_mcp.planning.pddl.sexpr) and what its users accept with it:
the mapping library's fact reader (the judge's) and re-planning's atoms. No UP parser for the reader
itself; UP only to write PDDL the way a generated model's export looks."""

from __future__ import annotations

import asyncio

import pytest

from tapas_mcp.errors import InvalidInput, PDDLError
from tapas_mcp.ops.replan import world_atom
from tapas_mcp.planning.mapping.facts import facts_from_pddl, ground_truth_info
from tapas_mcp.planning.pddl.sexpr import flat_atom, read_sexprs, render
from tapas_mcp.planning.pddl_io import load_pddl, write_pddl

DOMAIN = """(define (domain bw) (:requirements :strips :typing)
  (:types block - object)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (handempty))
  (:action pickup :parameters (?x - block)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)))))"""
PROBLEM = """(define (problem p) (:domain bw) (:objects a b - block)
  (:init (ontable a) (on b a) (clear b) (handempty))
  (:goal (and (on a b) (not (on b a)))))"""


def test_read_sexprs_tree_render_and_atoms():
    src, forms = read_sexprs("(On A  (b C)) ; a comment\n(d)")
    assert [render(f) for f in forms] == ["(on a (b c))", "(d)"]
    assert flat_atom(forms[1]) == ("d", []) and flat_atom(forms[0]) is None
    assert src.snippet(forms[0]) == "(On A (b C))"  # the source keeps the user's text


@pytest.mark.parametrize("text,why", [
    ("(a (b", "never closed"), ("(a))", "closes nothing"), ("x (a)", "outside"), ("", "empty"),
    ("(a \x00)", "NUL"), ("(" * 41 + ")" * 41, "nested more than 40"),
])
def test_read_sexprs_limits_are_structured_errors_with_positions(text, why):
    with pytest.raises(PDDLError, match=why) as e:
        read_sexprs(text)
    assert e.value.details.get("file") == "pddl"


def test_size_and_depth_limits_are_parameters():
    read_sexprs("(" * 12 + ")" * 12, max_depth=12)
    with pytest.raises(PDDLError, match="nested more than 12"):
        read_sexprs("(" * 13 + ")" * 13, max_depth=12)
    with pytest.raises(PDDLError, match="more than the limit of 10"):
        read_sexprs("(abcdefghijkl)", max_bytes=10)


def test_facts_read_the_same_through_comments_case_and_odd_whitespace():
    plain = facts_from_pddl(DOMAIN, PROBLEM)
    assert plain.objects == {"a": "block", "b": "block"} and plain.goal == [["on", "a", "b"]]
    assert ["on", "b", "a"] in plain.init and plain.predicates["on"] == ["block", "block"]
    odd_dom = "\ufeff; generated\r\n" + DOMAIN.upper().replace(" ", "\t").replace("\n", "\r\n")
    odd_prob = PROBLEM.replace(" (:init", " ; the state\n (:init\f").replace("(:goal", "(:GOAL\v")
    assert facts_from_pddl(odd_dom, odd_prob) == plain


def test_facts_of_ups_writer_and_of_every_ground_truth(llmp_dir):
    # UP's writer (what a generated model's PDDL export looks like) reads to the same objects and goal
    wd, wp = write_pddl(load_pddl(DOMAIN, PROBLEM).problem)
    written = facts_from_pddl(wd, wp)
    assert written.objects == {"a": "block", "b": "block"} and written.goal == [["on", "a", "b"]]
    # the seven LLM+P ground truths: every problem reads, with UP's own object list
    for d in sorted(p for p in llmp_dir.iterdir() if (p / "domain.pddl").is_file()):
        dom = (d / "domain.pddl").read_text()
        for n, prob in enumerate(sorted((d / "problems").glob("p*.pddl"))):
            facts = facts_from_pddl(dom, prob.read_text())
            assert facts.init and facts.goal, (d.name, prob.name)
            if n == 0:  # one UP parse per domain (the slow part)
                parsed = load_pddl(dom, prob.read_text())
                problem, names = parsed.problem, parsed.names
                assert set(facts.objects) == {names.obj(o.name) for o in problem.all_objects}, d.name


def test_a_generated_model_that_does_not_read_is_a_reason_not_a_crash(llmp_dir):
    from tapas_mcp.bench.judge import GroundTruth, judge_plan
    from tapas_mcp.results import PlanStep

    d = llmp_dir / "blocksworld"
    gt = GroundTruth((d / "domain.pddl").read_text(), (d / "problems" / "p01.pddl").read_text())
    plan = [PlanStep(index=0, action="pickup", args=["block_one"])]  # an object no ground-truth name matches

    async def validate(*_):  # never reached: nothing maps
        raise AssertionError("validated an unmapped plan")

    async def broken() -> tuple[str, str]:
        return "(define (domain x)", "(define (problem y))"

    got = asyncio.run(judge_plan(plan, gt, validate=validate, generated_pddl=broken))
    assert got["category"] == "unmappable" and "does not read" in got["reason"], got
    assert ground_truth_info(gt.domain, gt.problem).facts is not None


def test_replan_atoms_through_the_shared_reader():
    assert world_atom("(on\ta\r\n b) ; seen by the camera") == "(on a b)"
    assert world_atom("(forall (?x - block) (clear ?x))") == "(forall (?x - block) (clear ?x))"
    assert world_atom("(" * 11 + "p" + ")" * 11) == "(" * 11 + "p" + ")" * 11
    for bad in ("(" * 13 + "p" + ")" * 13, "(on a \x00)", "()"):
        with pytest.raises(InvalidInput, match="not one atom"):
            world_atom(bad)


def test_the_library_sits_below_bench_ops_and_agents_and_world_stays_data():
    import json
    import subprocess
    import sys

    code = ("import sys, json; import tapas_mcp.planning.mapping.plans, tapas_mcp.planning.mapping.steps, "
            "tapas_mcp.planning.mapping.facts, tapas_mcp.planning.mapping.predicates; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('tapas_mcp.bench', 'tapas_mcp.ops', "
            "'tapas_mcp.agents', 'tapas_mcp.server', 'tapas_mcp.cli', 'mcp', 'unified_planning')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
    code = ("import sys, json, tapas_mcp.world.vocabulary; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('tapas_mcp.planning'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_translator_signatures_through_the_shared_reader():
    from tapas_mcp.agents.translator import parse_pddl_signatures

    sig = parse_pddl_signatures("; generated\n" + DOMAIN.upper())
    assert sig == {"pickup": [("x", "block")]}
    assert parse_pddl_signatures("(define (domain x) (:action a :parameters (?p)") == {}  # truncated: the template
    assert parse_pddl_signatures("") == {}
