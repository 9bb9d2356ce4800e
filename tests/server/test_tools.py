"""The MCP surface, driven by a real MCP client in-process (no mocks of our own code)."""

from __future__ import annotations

import pytest
from mcp import Client

from tests.server.conftest import data

pytestmark = pytest.mark.anyio

EXPECTED_TOOLS = {
    "generate_domain", "generate_initial_state", "generate_goal", "load_pddl", "solve", "validate_plan",
    "get_workspace", "missing_or_incorrect_fluent", "action_modification", "missing_objects", "plan_task",
    "execute_skill", "get_world_state", "reset_world", "list_skills",
    "store_memory", "recall_memory", "forget_memory", "delete_workspace",
}

BW_DOMAIN = """
(define (domain bw)
  (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action stack :parameters (?x ?y)
    :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y))))
"""
BW_PROBLEM = """
(define (problem p) (:domain bw)
  (:objects a b)
  (:init (ontable a) (ontable b) (clear a) (clear b) (handempty))
  (:goal (on a b)))
"""


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def test_tools_are_listed_with_schemas_and_annotations(server):
    async with Client(server) as client:
        tools = {t.name: t for t in (await client.list_tools()).tools}
    assert EXPECTED_TOOLS <= set(tools)
    for name in EXPECTED_TOOLS:
        tool = tools[name]
        assert tool.description, name
        assert tool.input_schema["type"] == "object"
        assert tool.output_schema is not None, f"{name} has no outputSchema"
        assert tool.annotations is not None
        assert "ctx" not in tool.input_schema.get("properties", {})
    assert tools["validate_plan"].annotations.read_only_hint is True
    assert "workspace" in tools["solve"].input_schema["properties"]
    assert set(tools["solve"].input_schema["properties"]["planner"]["enum"]) >= {"auto", "fast-downward", "enhsp"}


async def test_solve_pddl_text_returns_validated_plan_and_workspace(server):
    async with Client(server) as client:
        res = await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM})
        out = data(res)
        assert not res.is_error, out
        assert out["workspace"].startswith("ws-") and out["created_workspace"] is True
        result = out["result"]
        assert result["status"] == "solved"
        assert result["planner"].startswith("fast-downward")
        assert [(s["action"], s["args"]) for s in result["plan"]] == [("pick-up", ["a"]), ("stack", ["a", "b"])]
        assert result["validation"]["valid"] is True
        plan_text = (await client.read_resource(f"tapas://workspaces/{out['workspace']}/plan")).contents[0].text
        assert "(stack a b)" in plan_text
        # validating a wrong plan against the same workspace names the failing step
        bad = data(await client.call_tool("validate_plan", {"workspace": out["workspace"], "plan": "(stack a b)"}))
        assert bad["result"]["valid"] is False and bad["result"]["failed_step"] == 0


async def test_client_authored_colour_size_tower_solves_with_numeric_planner(server, demo_code):
    async with Client(server) as client:
        d = data(await client.call_tool("generate_domain", {"code": demo_code["domain"]}))
        assert d["accepted"], d
        ws = d["workspace"]
        assert {a["name"] for a in d["summary"]["actions"]} == {"pick_up", "put_down", "stack", "unstack"}
        i = data(await client.call_tool("generate_initial_state", {"workspace": ws, "code": demo_code["initial_state"]}))
        assert i["accepted"], i
        g = data(await client.call_tool("generate_goal", {"workspace": ws, "code": demo_code["goal"]}))
        assert g["accepted"], g
        assert g["summary"]["numeric"] is True
        s = data(await client.call_tool("solve", {"workspace": ws}))
        result = s["result"]
        assert s["source"] == "code"
        assert result["status"] == "solved", result
        # a numeric planner, or Fast Downward on the bounded-integer compilation (size is static)
        assert result["planner"] in ("enhsp", "tamer") or result["compiled"] == "bounded-integers", result["planner"]
        assert "numeric" in (result["planner_reason"] or "").lower()
        assert result["validation"]["valid"] is True
        steps = [(st["action"], tuple(st["args"])) for st in result["plan"]]
        assert ("stack", ("red_block", "blue_block")) in steps and ("stack", ("green_block", "red_block")) in steps
        view = data(await client.call_tool("get_workspace", {"workspace": ws}))
        assert view["versions"] == {"domain": 1, "initial_state": 1, "goal": 1}
        assert view["has_complete_model"] is True and view["last_plan_status"] == "solved"
        code = (await client.read_resource(f"tapas://workspaces/{ws}/domain.py")).contents[0].text
        assert code == demo_code["domain"]
        pddl = (await client.read_resource(f"tapas://workspaces/{ws}/domain.pddl")).contents[0].text
        assert "(:functions" in pddl and "size" in pddl


async def test_domain_change_keeps_history_with_diff_and_rechecks_downstream(server, demo_code):
    async with Client(server) as client:
        ws = data(await client.call_tool("generate_domain", {"code": demo_code["domain"]}))["workspace"]
        await client.call_tool("generate_initial_state", {"workspace": ws, "code": demo_code["initial_state"]})
        await client.call_tool("generate_goal", {"workspace": ws, "code": demo_code["goal"]})
        # drop the numeric size constraint: a new domain version with a diff; downstream still builds
        relaxed = demo_code["domain"].replace("stack.add_precondition(LT(size(b), size(under)))\n", "")
        r = data(await client.call_tool("generate_domain", {"workspace": ws, "code": relaxed,
                                                            "reason": "no size constraint"}))
        assert r["accepted"] and r["version"] == 2
        assert "-stack.add_precondition(LT(size(b), size(under)))" in r["diff"]
        assert [d["stage"] for d in r["downstream"]] == ["initial_state", "goal"]
        assert all(d["ok"] for d in r["downstream"])
        history = (await client.read_resource(f"tapas://workspaces/{ws}/history")).contents[0].text
        assert "no size constraint" in history
        # optimistic concurrency: editing version 1 when 2 is current is a conflict, nothing written
        c = await client.call_tool("generate_domain", {"workspace": ws, "code": demo_code["domain"], "base_version": 1})
        assert c.is_error and data(c)["error"]["code"] == "conflict"
        view = data(await client.call_tool("get_workspace", {"workspace": ws}))
        assert view["versions"]["domain"] == 2


async def test_rejected_code_is_feedback_and_changes_nothing(server, demo_code):
    async with Client(server) as client:
        d = data(await client.call_tool("generate_domain", {"code": demo_code["domain"]}))
        ws = d["workspace"]
        bad = data(await client.call_tool("generate_domain", {"workspace": ws, "code": "import os\nos.system('id')\n"}))
        assert bad["accepted"] is False
        assert bad["issues"] and bad["issues"][0]["kind"] == "forbidden" and bad["issues"][0]["line"] == 1
        broken = data(await client.call_tool(
            "generate_initial_state", {"workspace": ws, "code": "problem.add_object(Object('a', Blok))\n"}))
        assert broken["accepted"] is False
        assert broken["issues"][0]["kind"] == "runtime" and broken["issues"][0]["part"] == "initial_state"
        assert broken["issues"][0]["line"] == 1
        view = data(await client.call_tool("get_workspace", {"workspace": ws}))
        assert view["versions"] == {"domain": 1}


async def test_bad_inputs_get_structured_errors(server):
    async with Client(server) as client:
        r = await client.call_tool("get_workspace", {"workspace": "../../etc/passwd"})
        assert r.is_error and data(r)["error"]["code"] == "invalid_input"
        r = await client.call_tool("get_workspace", {"workspace": "ws-aaaaaaaaaaaaaaaa"})
        assert r.is_error and data(r)["error"]["code"] == "not_found"
        r = await client.call_tool("generate_goal", {"description": "put a on b"})
        assert r.is_error and data(r)["error"]["code"] == "llm_not_configured"
        assert "code" in data(r)["error"]["hint"]
        r = await client.call_tool("solve", {"domain_pddl": "(define (domain x", "problem_pddl": "(define"})
        assert r.is_error and data(r)["error"]["code"] == "pddl_error"
        r = await client.call_tool("solve", {})
        assert r.is_error and data(r)["error"]["code"] == "invalid_input"
        r = await client.call_tool("solve", {"planner": "no-such-planner", "workspace": "ws-aaaaaaaaaaaaaaaa"})
        assert r.is_error  # rejected by the schema (enum)
        r = await client.call_tool("solve", {"bogus": 1})
        assert r.is_error
        # the server still answers afterwards
        ok = await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM})
        assert data(ok)["result"]["status"] == "solved"


async def test_unknown_and_mistyped_arguments_are_structured_errors(server):
    async with Client(server) as client:
        r = await client.call_tool("get_workspace", {"workspace": "ws-aaaaaaaaaaaaaaaa", "bogus": 1})
        err = data(r)["error"]
        assert r.is_error and err["code"] == "invalid_input" and err["details"]["unknown"] == ["bogus"]
        r = await client.call_tool("solve", {"workspace": 5})
        err = data(r)["error"]
        assert r.is_error and err["code"] == "invalid_input" and err["details"]["errors"][0]["field"] == "workspace"
        r = await client.call_tool("solve", {"workspace": "ws-aaaaaaaaaaaaaaaa", "timeout_s": -1})
        assert r.is_error and data(r)["error"]["code"] == "invalid_input"
