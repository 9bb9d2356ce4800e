"""translate_plan over a real in-process MCP client: the demo's colour tower (client-authored code,
solved by the numeric planner) -> instructions from the template; a PDDL blocksworld with a scripted
translator LLM (good reply, LLM down) and with the MCP sampling provider; the instructions
resource, and structured errors."""

from __future__ import annotations

import json

import pytest
from mcp import Client
from mcp.shared.exceptions import MCPError

from tapas_mcp.llm import LLMUnavailable
from tapas_mcp.server import build_server
from tapas_mcp.ops.runtime import LLMServices
from tests.agents.conftest import Agents
from tests.server.conftest import data
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def _solved_tower(client, demo_code) -> tuple[str, dict]:
    ws = data(await client.call_tool("generate_domain", {"code": demo_code["domain"]}))["workspace"]
    for stage in ("initial_state", "goal"):
        r = data(await client.call_tool(f"generate_{stage}", {"workspace": ws, "code": demo_code[stage]}))
        assert r["accepted"], r
    s = data(await client.call_tool("solve", {"workspace": ws}))
    assert s["result"]["status"] == "solved", s
    return ws, s


async def _solved_bw(client) -> tuple[str, dict]:
    """A small PDDL blocksworld (Fast Downward: quicker than the tower's numeric planner)."""
    s = data(await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}))
    assert s["result"]["status"] == "solved", s
    return s["workspace"], s


def _expected(step: dict) -> str:
    a, args = step["action"], step["args"]
    return {"pick_up": "Pick up {0}.", "pick-up": "Pick up {0}.", "put_down": "Put down {0}.",
            "stack": "Stack {0} on {1}.", "unstack": "Unstack {0} from {1}."}[a].format(*args)


async def test_tool_schema_and_template_translation_of_the_colour_tower(server, demo_code):
    async with Client(server) as client:
        tool = {t.name: t for t in (await client.list_tools()).tools}["translate_plan"]
        assert tool.output_schema is not None and tool.description and tool.annotations.read_only_hint is True
        props = tool.input_schema["properties"]
        assert set(props) == {"workspace", "plan_id", "use_llm"} and tool.input_schema["required"] == ["workspace"]
        assert all(props[p].get("description") for p in props)

        ws, s = await _solved_tower(client, demo_code)
        res = await client.call_tool("translate_plan", {"workspace": ws})
        out = data(res)
        assert not res.is_error, out
        assert out["source"] == "template" and out["plan_id"] == s["plan_id"] and out["cached"] is False
        plan = s["result"]["plan"]
        assert [i["text"] for i in out["instructions"]] == [_expected(st) for st in plan]
        assert [i["args"] for i in out["instructions"]] == [st["args"] for st in plan]
        assert "Stack red_block on blue_block." in out["markdown"]
        again = data(await client.call_tool("translate_plan", {"workspace": ws}))
        assert again["cached"] is False and again["instructions"] == out["instructions"]  # deterministic
        md = (await client.read_resource(f"tapas://workspaces/{ws}/instructions")).contents[0].text
        assert md.startswith("# Instructions for plan") and f"1. {_expected(plan[0])}" in md
        calls = json.loads((await client.read_resource(f"tapas://workspaces/{ws}/calls")).contents[0].text)
        assert [c["tool"] for c in calls[:2]] == ["translate_plan", "translate_plan"] and calls[0]["outcome"] == "ok"


async def test_structured_errors(server):
    async with Client(server) as client:
        res = await client.call_tool("translate_plan", {"workspace": "ws-aaaaaaaaaaaaaaaa"})
        assert res.is_error and data(res)["error"]["code"] == "not_found"
        ws = data(await client.call_tool("load_pddl", {"domain_pddl": "(define (domain d) (:requirements :strips)"
                                                                      " (:predicates (p)) (:action a :parameters ()"
                                                                      " :precondition (p) :effect (not (p))))"}))
        ws = ws["workspace"]
        res = await client.call_tool("translate_plan", {"workspace": ws})
        err = data(res)["error"]
        assert res.is_error and err["code"] == "invalid_input" and "solve" in err["hint"]
        res = await client.call_tool("translate_plan", {"workspace": ws, "plan_id": 0})
        assert res.is_error and data(res)["error"]["code"] == "invalid_input"
        res = await client.call_tool("translate_plan", {"workspace": ws, "bogus": 1})
        assert res.is_error and "bogus" in data(res)["error"]["message"]
        with pytest.raises(MCPError, match="no plan yet"):
            await client.read_resource(f"tapas://workspaces/{ws}/instructions")


async def test_scripted_translator_llm_then_unreachable_llm_falls_back(settings):
    down = {"now": False}

    def reply(request):  # one text per step, built from the drafts the prompt lists
        if down["now"]:
            raise LLMUnavailable("connection refused")
        lines = [ln for ln in request.messages[1].content.splitlines() if ln[:1].isdigit() and "draft:" in ln]
        texts = [{"index": int(ln.split(".")[0]), "text": "Carefully " + ln.split("draft: ")[1].lower()}
                 for ln in lines]
        return json.dumps({"instructions": texts})

    agents = Agents(translator=reply)
    mcp = build_server(settings, llm=LLMServices(agents, env={}))
    async with Client(mcp) as client:
        ws, s = await _solved_bw(client)
        out = data(await client.call_tool("translate_plan", {"workspace": ws}))
        assert out["source"] == "llm" and out["warnings"] == [] and out["usage"]["calls"] == 1
        assert [i["text"] for i in out["instructions"]] == [
            "Carefully " + _expected(st).lower() for st in s["result"]["plan"]]
        again = data(await client.call_tool("translate_plan", {"workspace": ws}))
        assert again["cached"] is True and again["instructions"] == out["instructions"]
        forced = data(await client.call_tool("translate_plan", {"workspace": ws, "use_llm": False}))
        assert forced["source"] == "template" and agents.calls("translator") == 1
        md = (await client.read_resource(f"tapas://workspaces/{ws}/instructions")).contents[0].text
        assert "Carefully" in md and "_source: llm_" in md
        # the LLM goes down: a new plan is still translated (by the template) and the tool does not fail
        down["now"] = True
        s2 = data(await client.call_tool("solve", {"workspace": ws}))
        res = await client.call_tool("translate_plan", {"workspace": ws})
        out = data(res)
        assert not res.is_error and out["plan_id"] == s2["plan_id"] and out["source"] == "template"
        assert "llm_unavailable" in out["warnings"][0] and out["usage"]["errors"] == 1


async def test_sampling_provider_translates_with_the_clients_model_and_falls_back_without_it(settings):
    from mcp_types import CreateMessageResult, TextContent

    from tapas_mcp.ops.runtime import LLMServices

    asked: list[str] = []

    async def sample(context, params):  # the client's "model": improves the drafts it is shown
        asked.append(params.system_prompt or "")
        user = params.messages[-1].content.text
        texts = [{"index": int(ln.split(".")[0]), "text": "Please " + ln.split("draft: ")[1].lower()}
                 for ln in user.splitlines() if ln[:1].isdigit() and "draft:" in ln]
        return CreateMessageResult(role="assistant", content=TextContent(type="text", text=json.dumps(texts)),
                                   model="client-llm")

    mcp = build_server(settings, llm=LLMServices(env={"TAPAS_LLM_PROVIDER": "sampling"}))
    async with Client(mcp, mode="legacy", sampling_callback=sample) as client:
        ws, s = await _solved_bw(client)
        out = data(await client.call_tool("translate_plan", {"workspace": ws}))
        assert out["source"] == "llm" and len(asked) == 1 and "Plan Translator" in asked[0]
        assert out["instructions"][0]["text"] == "Please " + _expected(s["result"]["plan"][0]).lower()
    async with Client(mcp) as client:  # 2026-07-28 connection: no back-channel -> template, not an error
        ws2, _ = await _solved_bw(client)
        res = await client.call_tool("translate_plan", {"workspace": ws2})
        out = data(res)
        assert not res.is_error and out["source"] == "template" and "llm_unavailable" in out["warnings"][0]
