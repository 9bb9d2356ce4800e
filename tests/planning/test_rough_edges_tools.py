"""Issue 13's rough edges at the MCP surface (real server in-process, real sandbox and planner):
validate_plan takes solve's plan list, get_workspace lists only readable resources, generate_goal
without a domain creates nothing, titles can be set, a goal that already holds is said, solve on an
unsolvable model names the unreachable goals, parser errors carry codes and hints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcp import Client

from tapas_mcp.config import load_settings
from tapas_mcp.server import build_server
from tests.server.conftest import data

pytestmark = pytest.mark.anyio

DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"
BW_DOMAIN = """(define (domain bw) (:requirements :strips :typing) (:types block)
 (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (holding ?x - block) (handempty))
 (:action pick :parameters (?x - block) :precondition (and (clear ?x) (ontable ?x) (handempty))
   :effect (and (holding ?x) (not (ontable ?x)) (not (clear ?x)) (not (handempty))))
 (:action put :parameters (?x - block ?y - block) :precondition (and (holding ?x) (clear ?y))
   :effect (and (on ?x ?y) (clear ?x) (handempty) (not (holding ?x)) (not (clear ?y)))))"""
BW_PROBLEM = """(define (problem p) (:domain bw) (:objects a b - block)
 (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (and (on a b))))"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    return build_server(load_settings(env={}, home=str(tmp_path_factory.mktemp("edges") / "home"), sandbox_workers=1))


async def _workspaces(client) -> list[dict]:
    return json.loads((await client.read_resource("tapas://workspaces")).contents[0].text)


async def test_validate_plan_accepts_the_plan_list_of_solve(server):
    async with Client(server) as client:
        out = data(await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}))
        plan = out["result"]["plan"]
        assert plan and {"index", "action", "args"} <= set(plan[0])
        ws = out["workspace"]
        for given in (plan, [{"action": s["action"], "args": s["args"]} for s in plan],
                      ["(pick a)", "put(a, b)"], "(pick a)\n(put a b)"):
            r = await client.call_tool("validate_plan", {"plan": given, "workspace": ws})
            assert not r.is_error, data(r)
            assert data(r)["result"]["valid"] is True, (given, data(r))
        bad = await client.call_tool("validate_plan", {"plan": plan[:1], "workspace": ws})
        assert not bad.is_error and data(bad)["result"]["valid"] is False
        assert data(bad)["result"]["unsatisfied_goals"] == ["on(a, b)"]
        typo = await client.call_tool("validate_plan", {"plan": [{"action": "pick", "arg": ["a"]}], "workspace": ws})
        assert typo.is_error and data(typo)["error"]["code"] == "invalid_input"


async def test_get_workspace_lists_only_resources_that_read(server):
    async with Client(server) as client:
        pddl_ws = data(await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}))["workspace"]
        code_ws = data(await client.call_tool("generate_domain", {"code": (DEMO / "domain.py").read_text()}))["workspace"]
        for ws, expected in ((pddl_ws, {"domain.pddl", "problem.pddl", "history", "calls"}),
                             (code_ws, {"domain.py", "domain.pddl", "problem.pddl", "history", "calls"})):
            view = data(await client.call_tool("get_workspace", {"workspace": ws}))
            names = {u.rsplit("/", 1)[1] for u in view["resources"]}
            assert names == expected, (ws, names)
            for uri in view["resources"]:
                assert (await client.read_resource(uri)).contents, uri  # every listed resource reads
        await client.call_tool("solve", {"workspace": pddl_ws})
        view = data(await client.call_tool("get_workspace", {"workspace": pddl_ws}))
        assert any(u.endswith("/plan") for u in view["resources"])


async def test_generate_goal_without_a_domain_is_refused_and_creates_nothing(server):
    async with Client(server) as client:
        before = await _workspaces(client)
        r = await client.call_tool("generate_goal", {"code": "problem.add_goal(on(a, b))"})
        assert r.is_error
        err = data(r)["error"]
        assert err["code"] == "invalid_input" and "domain" in err["message"] and "generate_domain" in err["hint"]
        r2 = await client.call_tool("generate_initial_state", {"code": "x = 1"})
        assert r2.is_error and data(r2)["error"]["details"]["missing"] == ["domain"]
        assert await _workspaces(client) == before
        # an existing workspace without the earlier stages: refused too, nothing committed
        ws = data(await client.call_tool("generate_domain", {"code": (DEMO / "domain.py").read_text()}))["workspace"]
        r3 = await client.call_tool("generate_goal", {"code": (DEMO / "goal.py").read_text(), "workspace": ws})
        assert r3.is_error and data(r3)["error"]["details"]["missing"] == ["initial_state"]
        assert data(await client.call_tool("get_workspace", {"workspace": ws}))["versions"] == {"domain": 1}


async def test_workspace_titles_can_be_set(server):
    async with Client(server) as client:
        out = data(await client.call_tool("generate_domain", {"code": (DEMO / "domain.py").read_text(),
                                                              "title": "colour tower"}))
        ws = out["workspace"]
        assert data(await client.call_tool("get_workspace", {"workspace": ws}))["title"] == "colour tower"
        await client.call_tool("generate_initial_state", {"code": (DEMO / "initial_state.py").read_text(), "workspace": ws})
        r = await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN, "title": "bw"})
        assert data(await client.call_tool("get_workspace", {"workspace": data(r)["workspace"]}))["title"] == "bw"
        r = await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM, "title": "bw solved",
                                             "workspace": data(r)["workspace"]})
        assert data(await client.call_tool("get_workspace", {"workspace": data(r)["workspace"]}))["title"] == "bw solved"
        long = await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN, "title": "x" * 201})
        assert long.is_error and data(long)["error"]["code"] == "invalid_input"
        titles = {w["id"]: w["title"] for w in await _workspaces(client)}
        assert titles[ws] == "colour tower"


async def test_a_goal_that_already_holds_is_said_in_code_and_pddl(server):
    async with Client(server) as client:
        ws = data(await client.call_tool("generate_domain", {"code": (DEMO / "domain.py").read_text()}))["workspace"]
        await client.call_tool("generate_initial_state", {"code": (DEMO / "initial_state.py").read_text(), "workspace": ws})
        g = data(await client.call_tool("generate_goal", {"code": "problem.add_goal(on_table(red_block))",
                                                          "workspace": ws}))
        assert g["accepted"] is True
        assert any("already hold" in i["message"] for i in g["issues"]), g["issues"]
        s = data(await client.call_tool("solve", {"workspace": ws}))
        assert s["result"]["status"] == "solved" and s["result"]["plan"] == []
        assert "already holds in the initial state" in s["result"]["message"]
        p = BW_PROBLEM.replace("(and (on a b))", "(and (ontable a))")
        load = data(await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN, "problem_pddl": p}))
        assert any("already holds" in n for n in load["notes"])


async def test_unsolvable_without_an_llm_names_the_unreachable_goal(server):
    p = BW_PROBLEM.replace(" (handempty))", ")")  # pick needs (handempty): on(a, b) is unreachable
    async with Client(server) as client:
        out = data(await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": p}))
        res = out["result"]
        assert res["status"] == "unsolvable"
        assert res["error"]["code"] == "unsolvable" and res["error"]["details"]["unreachable_goals"] == ["on(a, b)"]
        assert "on(a, b)" in res["error"]["hint"] and "on(a, b)" in res["message"]


async def test_parser_errors_and_domain_mismatch_at_the_surface(server):
    async with Client(server) as client:
        r = await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN,
                                                 "problem_pddl": BW_PROBLEM.replace("(on a b)", "(on a pkg9)")})
        err = data(r)["error"]
        assert r.is_error and err["code"] == "pddl_undeclared_name" and err["hint"] and "pkg9" in err["hint"]
        ok = data(await client.call_tool("load_pddl", {"domain_pddl": BW_DOMAIN,
                                                       "problem_pddl": BW_PROBLEM.replace("(:domain bw)", "(:domain other)")}))
        assert any("'other'" in n and "'bw'" in n for n in ok["notes"]), ok["notes"]
