"""Every tool result, error or not, is readable by a strict client: structured content (when present)
validates with ``jsonschema`` against the ``outputSchema`` the tool declares in ``tools/list``; an
error without structured content carries the ToolError JSON (code, message, hint) as text.

One session covers a success and an error of every listed tool (the coverage is asserted), in
client-authored mode first (no LLM: the LLM tools answer ``llm_not_configured``), then with
scripted LLM agents injected (the scripted replies test the result shapes, not model capability).
"""

from __future__ import annotations

import json
from collections import defaultdict

import pytest
from jsonschema import Draft202012Validator
from mcp import Client

from tapas_mcp.cli.demo import DEMO_BLOCKS
from tapas_mcp.llm import tool_reply
from tapas_mcp.ops.models import ToolError
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.server import build_server
from tests.agents.conftest import Agents, ok, py
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_GOAL, BLOCKSWORLD_INIT
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

pytestmark = pytest.mark.anyio

UNKNOWN_WS = "ws-aaaaaaaaaaaaaaaa"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


class Checked:
    """Calls tools through a real client and checks every result against the listed outputSchema."""

    def __init__(self, client: Client, tools: dict) -> None:
        self.client = client
        self.validators = {}
        for name, tool in tools.items():
            assert tool.output_schema is not None, f"{name} declares no outputSchema"
            Draft202012Validator.check_schema(tool.output_schema)
            self.validators[name] = Draft202012Validator(tool.output_schema)
        self.seen: dict[str, set[str]] = defaultdict(set)

    async def call(self, name: str, args: dict, *, expect: str) -> dict:
        """``expect``: 'ok' (not isError), 'rejected' (isError, structured result) or an error code."""
        res = await self.client.call_tool(name, args)
        text = res.content[0].text
        if res.structured_content is not None:
            errors = sorted(self.validators[name].iter_errors(res.structured_content), key=str)
            assert not errors, f"{name}{args}: structured content breaks the outputSchema: {errors[0].message}"
            assert isinstance(json.loads(text), dict), f"{name}: the text content is not the result's JSON"
        if expect == "ok":
            assert not res.is_error, f"{name}: {text[:500]}"
            assert res.structured_content is not None, name
            self.seen[name].add("ok")
            return res.structured_content
        assert res.is_error, f"{name}{args} should be an error: {text[:300]}"
        self.seen[name].add("error")
        if expect == "rejected":
            assert res.structured_content is not None, name
            return res.structured_content
        assert res.structured_content is None, f"{name}: an error must not pose as the result model"
        err = ToolError.model_validate_json(text)
        assert err.error.code == expect, f"{name}{args}: {err.error}"
        assert err.error.message
        return err.model_dump()


async def test_every_tool_result_validates_against_its_output_schema(server, settings, demo_code, monkeypatch):
    for key in ("TAPAS_LLM_PROVIDER", "TAPAS_LLM_MODEL", "TAPAS_LLM_API_KEY"):
        monkeypatch.delenv(key, raising=False)
    async with Client(server) as client:
        listed = {t.name: t for t in (await client.list_tools()).tools}
        c = Checked(client, listed)

        # every tool: an unknown argument is a structured invalid_input error
        for name in listed:
            err = await c.call(name, {"bogus_argument": 1}, expect="invalid_input")
            assert "bogus_argument" in err["error"]["message"]

        unknown = await client.call_tool("no_such_tool", {})
        assert unknown.is_error and unknown.structured_content is None
        assert ToolError.model_validate_json(unknown.content[0].text).error.code == "invalid_input"

        # client-authored mode
        ws = (await c.call("generate_domain", {"code": BLOCKSWORLD_DOMAIN}, expect="ok"))["workspace"]
        rejected = await c.call("generate_domain", {"code": "import os\nos.system('id')\n"}, expect="rejected")
        assert rejected["accepted"] is False and rejected["issues"], rejected
        # a goal before its domain is refused before any workspace is created (not a rejected submission)
        early = await c.call("generate_goal", {"code": BLOCKSWORLD_GOAL}, expect="invalid_input")
        assert early["error"]["details"]["missing"], early
        await c.call("generate_initial_state", {"workspace": ws, "code": BLOCKSWORLD_INIT}, expect="ok")
        await c.call("generate_initial_state", {"workspace": UNKNOWN_WS, "code": BLOCKSWORLD_INIT}, expect="not_found")
        await c.call("generate_goal", {"workspace": ws, "code": BLOCKSWORLD_GOAL}, expect="ok")
        await c.call("generate_goal", {"workspace": ws}, expect="invalid_input")
        nollm = await c.call("generate_domain", {"description": "blocks on a table"}, expect="llm_not_configured")
        assert "code" in nollm["error"]["hint"]

        solved = await c.call("solve", {"workspace": ws}, expect="ok")
        assert solved["result"]["status"] == "solved"
        await c.call("solve", {"workspace": UNKNOWN_WS}, expect="not_found")
        plan = "\n".join(f"({s['action']} {' '.join(s['args'])})" for s in solved["result"]["plan"])
        await c.call("validate_plan", {"workspace": ws, "plan": plan}, expect="ok")
        missing = await c.call("validate_plan", {}, expect="invalid_input")
        assert "plan" in missing["error"]["message"]
        await c.call("get_workspace", {"workspace": ws}, expect="ok")
        await c.call("get_workspace", {"workspace": UNKNOWN_WS}, expect="not_found")
        await c.call("translate_plan", {"workspace": ws, "use_llm": False}, expect="ok")
        await c.call("translate_plan", {"workspace": UNKNOWN_WS}, expect="not_found")

        # shared domains: publish, start from it, a change proposed (the default policy), accepted
        pub = await c.call("publish_domain", {"workspace": ws, "name": "bw-schema"}, expect="ok")
        assert (pub["outcome"], pub["version"]) == ("published", 1), pub
        await c.call("publish_domain", {"workspace": ws, "name": "bw-schema"}, expect="conflict")
        started = await c.call("generate_initial_state", {"code": BLOCKSWORLD_INIT, "domain_ref": "bw-schema"},
                               expect="ok")
        changed = await c.call("generate_domain", {"workspace": started["workspace"],
                                                   "code": BLOCKSWORLD_DOMAIN + "# shared\n"}, expect="ok")
        assert changed["shared_domain"]["outcome"] == "proposed", changed
        done = await c.call("decide_domain_update", {"name": "bw-schema", "version": 2, "decision": "accept"},
                            expect="ok")
        assert done["outcome"] == "applied" and done["checked"][0]["workspace"] == ws, done
        await c.call("decide_domain_update", {"name": "bw-schema", "version": 2, "decision": "reject"},
                     expect="conflict")
        await c.call("solve", {"problem_pddl": BW_PROBLEM, "domain_ref": "nope"}, expect="not_found")

        pd = (await c.call("load_pddl", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}, expect="ok"))
        await c.call("load_pddl", {"domain_pddl": "(define (domain"}, expect="pddl_error")
        await c.call("solve", {"workspace": pd["workspace"]}, expect="ok")
        gone = await c.call("delete_workspace", {"workspace": pd["workspace"]}, expect="ok")
        assert gone["deleted"] == pd["workspace"] and gone["removed"]["artifacts"] == 2, gone
        await c.call("delete_workspace", {"workspace": pd["workspace"]}, expect="not_found")
        await c.call("delete_workspace", {"workspace": "../x"}, expect="not_found")

        for name, args in (("debug", {"workspace": ws}),
                           ("missing_or_incorrect_fluent", {"workspace": ws, "fluent_name": "color",
                                                            "fluent_description": "the colour of a block"}),
                           ("action_modification", {"workspace": ws, "action_name": "stack",
                                                    "change_description": "only on a larger block"}),
                           ("missing_objects", {"workspace": ws, "object_type": "Block",
                                                "object_description": "a fourth block"}),
                           ("plan_task", {"domain_description": "blocks", "initial_state_description": "a, b",
                                          "goal_description": "a on b"})):
            await c.call(name, args, expect="llm_not_configured")

        # memory
        stored = await c.call("store_memory", {"summary": "for problems with a fridge, close it at the end"},
                              expect="ok")
        await c.call("recall_memory", {"query": "put the salmon in the fridge"}, expect="ok")
        await c.call("recall_memory", {"query": "x", "k": 0}, expect="invalid_input")
        await c.call("forget_memory", {"id": stored["id"]}, expect="ok")
        await c.call("forget_memory", {"id": stored["id"]}, expect="not_found")

        # worlds
        await c.call("list_skills", {"world": "kitchen"}, expect="ok")
        await c.call("list_skills", {"world": "mars"}, expect="invalid_input")
        await c.call("reset_world", {"world": "tabletop", "scenario": "three_blocks"}, expect="ok")
        await c.call("reset_world", {"world": "kitchen", "scenario": "moon"}, expect="bad_args")
        skill = await c.call("execute_skill", {"world": "tabletop", "skill": "pick", "args": {"block": "red"}},
                             expect="ok")
        assert skill["success"] is True
        await c.call("execute_skill", {"world": "mars", "skill": "pick"}, expect="invalid_input")
        await c.call("get_world_state", {"world": "tabletop"}, expect="ok")

        demo = demo_code
        tower = (await c.call("generate_domain", {"code": demo["domain"]}, expect="ok"))["workspace"]
        for stage, tool in (("initial_state", "generate_initial_state"), ("goal", "generate_goal")):
            await c.call(tool, {"workspace": tower, "code": demo[stage]}, expect="ok")
        assert (await c.call("solve", {"workspace": tower}, expect="ok"))["result"]["status"] == "solved"
        executed = await c.call("execute_plan", {"workspace": tower, "world": "tabletop", "scenario": "custom",
                                                 "blocks": DEMO_BLOCKS, "use_llm": False, "image": False},
                                expect="ok")
        assert executed["status"] == "success", executed
        await c.call("execute_plan", {"workspace": UNKNOWN_WS, "world": "tabletop"}, expect="not_found")

        # LLM mode (scripted agents)
        agents = Agents(
            domain_generator=[py(BLOCKSWORLD_DOMAIN), tool_reply("reject_request", reason="`on` covers it"),
                              tool_reply("reject_request", reason="stack already checks it"),
                              py(BLOCKSWORLD_DOMAIN)],
            initial_state_generator=[tool_reply("reject_request", reason="three blocks are enough"),
                                     py(BLOCKSWORLD_INIT)],
            goal_generator=[py(BLOCKSWORLD_GOAL)],
            critic=[ok()] * 4,
        )
        # the same home, served by a runtime whose LLM services are the scripted agents
        async with Client(build_server(settings, llm=LLMServices(agents, env={}))) as llm_client:
            c.client = llm_client
            gen = await c.call("generate_domain", {"description": "blocks on a table"}, expect="ok")
            assert gen["mode"] == "llm" and gen["accepted"]
            for name, args in (("missing_or_incorrect_fluent", {"workspace": ws, "fluent_name": "on",
                                                                "fluent_description": "a block on another"}),
                               ("action_modification", {"workspace": ws, "action_name": "stack",
                                                        "change_description": "the target must be clear"}),
                               ("missing_objects", {"workspace": ws, "object_type": "Block",
                                                    "object_description": "a fourth block"})):
                out = await c.call(name, args, expect="ok")
                assert out["decision"] == "rejected", out
            planned = await c.call("plan_task", {"domain_description": "blocks", "initial_state_description": "three",
                                                 "goal_description": "b2 on b3"}, expect="ok")
            assert planned["status"] == "solved", planned
            assert (await c.call("debug", {"workspace": ws}, expect="ok"))["outcome"] == "already_ok"

    missing = {name: {"ok", "error"} - c.seen[name] for name in listed if {"ok", "error"} - c.seen[name]}
    assert not missing, f"result shapes not checked: {missing}"


async def test_tools_list_is_compact_portable_and_described(server):
    async with Client(server) as client:
        tools = (await client.list_tools()).tools
    wire = json.dumps([t.model_dump(mode="json", by_alias=True, exclude_none=True) for t in tools],
                      separators=(",", ":"))
    # an LLM client pays for the listing on every turn: 40 KB, compact JSON (60 KB before output schemas
    # were shared between tools and nested models published by their field names)
    assert len(wire) <= 40_000, f"tools/list is {len(wire)} bytes"
    assert '"title":"' not in json.dumps([t.output_schema for t in tools], separators=(",", ":")).replace(
        '"title":{', "")  # no auto-generated titles (a property named `title` is kept)

    def bare(node, path):  # a schema that constrains nothing is unportable (the Inspector warns)
        if isinstance(node, dict):
            if node == {} or (set(node) <= {"description", "default"} and path[-1] != "properties"):
                raise AssertionError(f"unconstrained schema at {'.'.join(path)}")
            if isinstance(node.get("type"), list):  # the Inspector's "type-union" warning (anyOf is portable)
                raise AssertionError(f"type list at {'.'.join(path)}")
            for key, sub in node.items():
                if key in ("properties", "$defs"):
                    for name, s in sub.items():
                        bare(s, path + [key, name])
                elif key in ("items", "additionalProperties", "anyOf", "not"):
                    bare(sub, path + [key])
        elif isinstance(node, list):
            for i, sub in enumerate(node):
                bare(sub, path + [str(i)])

    by_name = {t.name: t for t in tools}
    for t in tools:
        assert len(t.description) >= 60 and "\n        " not in t.description, t.name
        for name, prop in t.input_schema["properties"].items():
            assert prop.get("description"), f"{t.name}.{name} has no description"
        bare(t.input_schema, [t.name, "inputSchema"])
        bare(t.output_schema, [t.name, "outputSchema"])
        assert t.output_schema["type"] == "object" and "$defs" not in t.output_schema, t.name
        if "properties" not in t.output_schema:  # a result another tool returns too: named, and described there
            first = t.output_schema["description"].removeprefix("the same result as ").split()[0]
            assert "properties" in by_name[first].output_schema, t.name
            assert t.output_schema["required"] == by_name[first].output_schema["required"], t.name
    shared = sorted(t.name for t in tools if "properties" not in t.output_schema)
    assert shared == ["action_modification", "decide_domain_update", "generate_goal", "generate_initial_state",
                      "missing_objects", "reset_world"], shared
