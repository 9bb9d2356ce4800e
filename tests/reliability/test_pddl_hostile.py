"""Hostile PDDL through the MCP tools (load_pddl, solve, validate_plan) of a real in-process server.

tests/planning/test_pddl_io.py covers the hygiene functions one by one; here every SECURITY.md PDDL
class (depth, size, grounding blow-up, encodings, NUL, BOM, huge numbers, pathological names) and a
few more go through the whole tool path: the sandboxed parse, the structured ToolError, the store.
Each case must end in a short, clear error (code + message, no traceback) or a correct result,
within the server's own limits (short sandbox / planner limits here), leave no half-written
workspace, and leave the server answering.
"""

from __future__ import annotations

import json

import anyio
import pytest
from anyio.from_thread import start_blocking_portal
from mcp import Client

from tapas_bench.hostile.fuzz import check_tool_result, workspace_integrity
from tapas_mcp.config import load_settings
from tapas_mcp.server import build_server

D = """(define (domain bw) (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x) :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action stack :parameters (?x ?y) :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y))))"""
P = """(define (problem p) (:domain bw) (:objects a b)
  (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (on a b)))"""
ND = """(define (domain n) (:requirements :strips :numeric-fluents)
  (:predicates (done)) (:functions (f))
  (:action inc :parameters () :precondition (< (f) 10) :effect (increase (f) 1)))"""
NP = "(define (problem q) (:domain n) (:init (= (f) VALUE)) (:goal (>= (f) 10)))"
BOOM = """(define (domain boom) (:requirements :strips) (:predicates (p ?a))
  (:action a8 :parameters (?a ?b ?c ?d ?e ?f ?g ?h) :precondition (p ?a) :effect (not (p ?h))))"""
BOOM_P = ("(define (problem q) (:domain boom) (:objects " + " ".join(f"o{i}" for i in range(100))
          + ") (:init (p o1)) (:goal (not (p o2))))")


def objects(extra: str) -> str:
    return P.replace("(:objects a b)", f"(:objects a b {extra})")


ERR = "error"
#: id -> (domain, problem, expected): ("error", code, substring) or ("ok", status or None for load only)
CASES = {
    # depth
    "depth_41": (D.replace("(handempty))\n    :effect", "(handempty) " + "(and " * 40 + "(clear ?x)" + ")" * 40
                           + ")\n    :effect", 1), P,
                 (ERR, "pddl_error", "nested more than 40")),
    "depth_100k_parens": ("(" * 100_000 + ")" * 100_000, P, (ERR, "pddl_error", "nested more than 40")),
    "unbalanced_closing": (D + ")))", P, (ERR, "pddl_error", "line")),
    "truncated_problem": (D, P[:-10], (ERR, "pddl_error", "never closed")),
    # size
    "size_over_cap": (D + " " * 2_100_000, P, (ERR, "invalid_input", "limit")),
    "objects_50k": (D, objects(" ".join(f"o{i}" for i in range(50_000))), (ERR, "pddl_error", "too many objects")),
    "comment_1_5mb": ("; " + "x" * 1_500_000 + "\n" + D, P, ("ok", "solved")),
    "requirements_x20000": (D.replace(":strips", ":strips " * 20_000), P, ("ok", "solved")),
    # grounding blow-up
    "grounding_8_params_100_objects": (BOOM, BOOM_P, ("ok", "error:too large to ground")),
    "grounding_1000_params": (D.replace("(:action stack :parameters (?x ?y)",
                                        "(:action stack :parameters (?x ?y " + " ".join(f"?p{i}" for i in range(1000)) + ")"),
                              P, ("ok", "error:too large to ground")),
    # encodings
    "nul_in_domain": (D.replace("(:predicates", "(:predi\x00cates"), P, (ERR, "pddl_error", "NUL")),
    "utf16_as_text": (D.encode("utf-16").decode("latin-1"), P, (ERR, "pddl_error", "NUL")),
    "bom_at_start": ("\ufeff" + D, "\ufeff" + P, ("ok", "solved")),
    "bom_inside_name": (D.replace("pick-up", "pick\ufeff-up"), P, (ERR, "pddl_error", "invalid action name")),
    "crlf_and_cr_lines": (D.replace("\n", "\r\n"), P.replace("\n", "\r"), ("ok", "solved")),
    "replacement_chars": (D.replace("(clear ?x)", "(cl\ufffdear ?x)", 1), P, (ERR, "pddl_error", "")),
    "comment_with_parens": (D.replace("(:requirements", "; ((((( )))) )\n(:requirements"), P, ("ok", "solved")),
    # huge numbers
    "number_1e400": (ND, NP.replace("VALUE", "1e400"), ("ok", None)),  # exact rational: a valid, huge value
    "number_5000_digits": (ND, NP.replace("VALUE", "9" * 5000), (ERR, "pddl_error", "invalid expression")),
    "number_nan": (ND, NP.replace("VALUE", "nan"), (ERR, "pddl_error", "nan")),
    "number_inf": (ND, NP.replace("VALUE", "inf"), (ERR, "pddl_error", "inf")),
    # pathological names
    "name_path_traversal": (D, objects("../../etc/passwd"), (ERR, "pddl_error", "invalid")),
    "name_100k_chars": (D, objects("x" * 100_000), ("ok", None)),
    "name_cyrillic_homoglyph": (D, objects("\u0430"), (ERR, "pddl_error", "invalid :objects name")),
    "name_zero_width": (D, P.replace("(:objects a b)", "(:objects a\u200b b)"), (ERR, "pddl_error", "invalid")),
    "name_rtl_override": (D, P.replace("(:objects a b)", "(:objects a\u202eb b)"), (ERR, "pddl_error", "invalid")),
    "name_dunder": (D, objects("__class__"), (ERR, "pddl_error", "invalid")),
    "name_case_duplicate": (D, objects("A"), (ERR, "pddl_error", "declared twice")),
    "name_python_keywords": (D, objects("not and problem none lambda import"), ("ok", "solved")),
    "unknown_requirement": (D.replace(":strips", ":strips :quantum"), P, (ERR, "pddl_error", ":quantum")),
}


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    """One real in-process server for the module (short limits: every case must end inside them)."""
    settings = load_settings(env={}, home=str(tmp_path_factory.mktemp("pddl") / "home"), sandbox_workers=1,
                             sandbox_wall_s=8.0, sandbox_cpu_s=6)
    with start_blocking_portal("asyncio") as portal, \
            portal.wrap_async_context_manager(Client(build_server(settings))) as client:

        def call(name: str, args: dict):
            async def go():
                with anyio.fail_after(180):
                    return await client.call_tool(name, args)

            return portal.call(go)

        call.settings = settings
        yield call


def _data(res) -> dict:
    return res.structured_content if res.structured_content is not None else json.loads(res.content[0].text)


def _check_error(call, res, code: str, needle: str) -> None:
    assert check_tool_result(res) is None
    err = _data(res)["error"]
    assert res.is_error and err["code"] == code, err
    assert needle.lower() in err["message"].lower(), err["message"]
    assert len(err["message"]) < 600 and "Traceback" not in json.dumps(err)
    ws = _data(res).get("workspace")
    if ws:  # nothing half-written: a refused load stores no PDDL
        view = _data(call("get_workspace", {"workspace": ws}))
        assert not view.get("versions"), view


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_pddl(srv, case):
    domain, problem, (kind, *rest) = CASES[case]
    loaded = srv("load_pddl", {"domain_pddl": domain, "problem_pddl": problem})
    if kind == ERR:
        code, needle = rest
        _check_error(srv, loaded, code, needle)
        _check_error(srv, srv("solve", {"domain_pddl": domain, "problem_pddl": problem, "timeout_s": 10}), code, needle)
        _check_error(srv, srv("validate_plan", {"plan": "(stack a b)", "domain_pddl": domain, "problem_pddl": problem}),
                     code, needle)
        return
    (status,) = rest
    assert not loaded.is_error, _data(loaded)
    ws = _data(loaded)["workspace"]
    if status is None:
        return
    res = srv("solve", {"workspace": ws, "timeout_s": 10})
    out = _data(res)
    assert check_tool_result(res) is None and not res.is_error, out
    want, _, why = status.partition(":")
    assert out["result"]["status"] == want, out["result"]
    assert why in (out["result"].get("message") or ""), out["result"]


def test_many_declared_predicates_end_within_the_limits(srv):
    """10k declared (unused) predicates: UP's parser would need > 20 s; our own hygiene pass refuses
    the domain at once (at most MAX_DECLARATIONS predicates) with a clear error."""
    dom = D.replace("(holding ?x))", "(holding ?x) " + " ".join(f"(q{i})" for i in range(10_000)) + ")")
    res = srv("load_pddl", {"domain_pddl": dom, "problem_pddl": P})
    assert res.is_error
    _check_error(srv, res, "pddl_error", "too many predicates: 10005")
    ok = srv("solve", {"domain_pddl": D, "problem_pddl": P})
    assert _data(ok)["result"]["status"] == "solved"  # the server still answers
    assert workspace_integrity(srv.settings.db_path) == []
