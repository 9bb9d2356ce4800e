"""LLM-mode MCP tools through a real in-process mcp.Client (scripted LLM agents injected through
``build_server(settings, llm=...)``): questions in both protocol eras (push elicitation on legacy
connections, MRTR input-required results on 2026-07-28 ones, the needs_input fallback for clients
that cannot elicit), progress notifications, outer-client adaptation, no-backend errors."""

from __future__ import annotations

import json

import pytest
from mcp import Client
from mcp_types import ElicitResult

from tapas_mcp.llm import tool_reply
from tapas_mcp.server import build_server
from tapas_mcp.ops.runtime import LLMServices
from tests.agents.conftest import Agents, ok, py
from tests.agents.scenarios import BW_INIT_NL, BW_NL, COLOUR_DOMAIN, COLOUR_INIT
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT
from tests.server.conftest import data

pytestmark = pytest.mark.anyio

GOAL_NL = "place the blue block on the red block"
QUESTIONS = [{"id": f"color_{b}", "question": f"What colour is block {b}?", "type": "string"} for b in ("b1", "b2", "b3")]
ANSWERS = {"color_b1": "red", "color_b2": "green", "color_b3": "blue"}


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def figure1_agents() -> Agents:
    """Domain, init, goal; the goal needs colours -> fluent request -> the init generator asks."""
    return Agents(
        domain_generator=[py(BLOCKSWORLD_DOMAIN), py(COLOUR_DOMAIN)],
        initial_state_generator=[py(BLOCKSWORLD_INIT), tool_reply("ask_user", questions=QUESTIONS)],
        goal_generator=[tool_reply("missing_or_incorrect_fluent", fluent_name="color",
                                   fluent_description="the colour of each block")],
        critic=[ok(), ok(), ok()],
    )


def llm_server(settings, agents):
    return build_server(settings, llm=LLMServices(agents, env={}))


async def test_tools_listed_with_schemas(settings):
    async with Client(llm_server(settings, Agents())) as client:
        tools = {t.name: t for t in (await client.list_tools()).tools}
    for name in ("missing_or_incorrect_fluent", "action_modification", "missing_objects", "plan_task"):
        assert tools[name].output_schema is not None and tools[name].description
        assert "ctx" not in tools[name].input_schema["properties"]
    assert set(tools["missing_or_incorrect_fluent"].input_schema["required"]) == {
        "workspace", "fluent_name", "fluent_description"}


async def test_plan_task_figure1_with_elicitation_legacy(settings):
    agents = figure1_agents()
    # after the user's answers: the init generator writes the colours, the goal generator the goal
    agents.add("initial_state_generator", py(COLOUR_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b3, b1))\n"))
    agents.add("critic", ok(), ok())
    agents.add("intent_checker", '{"score": 0.95, "violated": [], "feedback": "ok"}')
    asked = []

    async def elicit(context, params):
        asked.append(params)
        return ElicitResult(action="accept", content=ANSWERS)

    progress: list[str] = []
    values: list[float] = []

    async def on_progress(p, total, message):
        progress.append(message or "")
        values.append(p)

    async with Client(llm_server(settings, agents), mode="legacy", elicitation_callback=elicit) as client:
        res = await client.call_tool("plan_task", {"domain_description": BW_NL, "initial_state_description": BW_INIT_NL,
                                                   "goal_description": GOAL_NL}, progress_callback=on_progress)
        out = data(res)
        assert not res.is_error, out
        assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True
        assert len(asked) == 1 and set(asked[0].requested_schema["properties"]) == set(ANSWERS)
        assert "What colour is block b1?" in asked[0].message
        assert out["versions"] == {"domain": 2, "initial_state": 2, "goal": 1}
        assert [a["decision"] for a in out["adaptations"]] == ["applied"]
        assert values == sorted(values) and values[-1] == 1.0  # increasing, then done
        assert any("critic σ=" in m for m in progress) and any("requests missing_or_incorrect_fluent" in m
                                                                for m in progress)
        assert out["llm_usage"]["calls"] == 13 and out["llm_usage"]["agents"]["critic"]["calls"] == 5
        assert out["intent_check"]["verdict"] == "satisfied"  # one more call: the plan-intent check
        assert len(res.content[0].text) < 40_000  # well under 10k tokens
        answered = agents("initial_state_generator").requests[-1].messages[-1]
        assert answered.role == "tool" and '"color_b1": "red"' in answered.content  # the answers reached the LLM
        print(f"USAGE figure1_elicitation (plan_task): {out['llm_usage']['calls']} LLM calls, "
              f"{out['llm_usage']['total_tokens']} tokens (estimated)")
        hist = json.loads((await client.read_resource(
            f"tapas://workspaces/{out['workspace']}/history")).contents[0].text)
        assert any(h["kind"] == "domain" and h["version"] == 2 and h["author"] == "domain_generator"
                   and "+color = Fluent" in (h["diff"] or "") for h in hist)
    assert agents.remaining() == {}


def answered_agents() -> Agents:
    agents = figure1_agents()
    agents.add("initial_state_generator", py(COLOUR_INIT))
    agents.add("goal_generator", py("problem.add_goal(on(b3, b1))\n"))
    agents.add("critic", ok(), ok())
    return agents


def assert_same_conversations_continued(agents: Agents) -> None:
    """After the answer: the init generator's request carries its own ask_user call and the answers as its
    result, the goal generator's its fluent request and its result; no stage was regenerated."""
    init = agents("initial_state_generator").requests[-1].messages
    assert init[-2].tool_calls[0].name == "ask_user" and init[-1].tool_call_id == init[-2].tool_calls[0].id
    assert '"color_b1": "red"' in init[-1].content
    goal = agents("goal_generator").requests[-1].messages
    assert goal[-2].tool_calls[0].name == "missing_or_incorrect_fluent" and "applied by" in goal[-1].content
    assert {a: agents.calls(a) for a in ("domain_generator", "initial_state_generator", "goal_generator", "critic")} == {
        "domain_generator": 2, "initial_state_generator": 3, "goal_generator": 2, "critic": 5}


async def test_plan_task_modern_client_answers_inline_mrtr_and_the_call_finishes(settings):
    agents = answered_agents()
    asked = []

    async def elicit(context, params):
        asked.append(params)
        return ElicitResult(action="accept", content=ANSWERS)

    async with Client(llm_server(settings, agents), elicitation_callback=elicit) as client:  # mode="auto"
        assert client.protocol_version == "2026-07-28"
        res = await client.call_tool("plan_task", {"domain_description": BW_NL, "initial_state_description": BW_INIT_NL,
                                                   "goal_description": GOAL_NL})
        out = data(res)
        assert not res.is_error and out["status"] == "solved", out
        assert out["solve"]["validation"]["valid"] is True and out["versions"] == {
            "domain": 2, "initial_state": 2, "goal": 1}
        assert len(asked) == 1 and set(asked[0].requested_schema["properties"]) == set(ANSWERS)
        assert "What colour is block b1?" in asked[0].message
        # the retry continued the suspended conversations: only the init and goal generations ran
        assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]
        assert [a["decision"] for a in out["adaptations"]] == ["applied"]
        made = sum(b.calls for b in agents.backends.values())
        # one tool call from the client's view: its usage counts the rounds before and after the answer
        # (the intent checker has no scripted reply: its one call fails, the check reports not_run)
        assert out["llm_usage"]["calls"] == made == 13 and out["llm_usage"]["errors"] == 1, out["llm_usage"]
        assert out["llm_usage"]["agents"]["domain_generator"]["calls"] == agents.calls("domain_generator")
        assert out["llm_usage"]["agents"]["critic"]["calls"] == agents.calls("critic") == 5
        assert out["llm_usage"]["total_tokens"] > 0
        print(f"USAGE figure1_mrtr (plan_task, one call): {made} LLM calls, "
              f"{out['llm_usage']['total_tokens']} tokens (estimated)")
    assert_same_conversations_continued(agents)
    assert agents.remaining() == {}


async def test_plan_task_modern_client_that_declines_gets_needs_input(settings):
    agents = figure1_agents()

    async def elicit(context, params):
        return ElicitResult(action="decline")

    async with Client(llm_server(settings, agents), elicitation_callback=elicit) as client:
        out = data(await client.call_tool("plan_task", {"domain_description": BW_NL,
                                                        "initial_state_description": BW_INIT_NL,
                                                        "goal_description": GOAL_NL}))
    assert out["status"] == "needs_input" and [q["id"] for q in out["questions"]] == list(ANSWERS) and out["resume"]
    assert agents.remaining() == {}


@pytest.mark.parametrize("mode", ["auto", "legacy"])
async def test_plan_task_needs_input_without_elicitation_then_answers(settings, mode):
    agents = figure1_agents()
    async with Client(llm_server(settings, agents), mode=mode) as client:  # no elicitation callback
        res = await client.call_tool("plan_task", {"domain_description": BW_NL, "initial_state_description": BW_INIT_NL,
                                                   "goal_description": GOAL_NL})
        out = data(res)
        assert not res.is_error and out["status"] == "needs_input", out
        assert [q["id"] for q in out["questions"]] == list(ANSWERS) and out["resume"]
        ws = out["workspace"]
        agents.add("initial_state_generator", py(COLOUR_INIT))
        agents.add("goal_generator", py("problem.add_goal(on(b3, b1))\n"))
        agents.add("critic", ok(), ok())
        res2 = await client.call_tool("plan_task", {"workspace": ws, "answers": ANSWERS})
        out2 = data(res2)
        assert out2["status"] == "solved" and out2["solve"]["validation"]["valid"] is True, out2
        assert [s["stage"] for s in out2["stages"]] == ["initial_state", "goal"]
        calls = out["llm_usage"]["calls"] + out2["llm_usage"]["calls"]
        tokens = out["llm_usage"]["total_tokens"] + out2["llm_usage"]["total_tokens"]
        print(f"USAGE figure1_needs_input (plan_task x2, {mode}): {calls} LLM calls, {tokens} tokens (estimated)")
    assert_same_conversations_continued(agents)
    assert agents.remaining() == {}


async def test_outer_client_fluent_request_and_rejection(settings):
    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)], initial_state_generator=[py(BLOCKSWORLD_INIT)],
                    critic=[ok(), ok()])
    async with Client(llm_server(settings, agents)) as client:
        d = data(await client.call_tool("generate_domain", {"description": BW_NL}))
        ws = d["workspace"]
        assert d["accepted"] and d["mode"] == "llm"
        i = data(await client.call_tool("generate_initial_state", {"description": BW_INIT_NL, "workspace": ws}))
        assert i["accepted"]
        # a false positive from the client: rejected, domain unchanged
        agents.add("domain_generator", tool_reply("reject_request", reason="`clear` already exists"))
        r = data(await client.call_tool("missing_or_incorrect_fluent", {
            "workspace": ws, "fluent_name": "clear", "fluent_description": "nothing on top of the block"}))
        assert r["decision"] == "rejected" and "already exists" in r["reason"] and r["version"] == 1
        # a justified one: applied, the existing initial state is regenerated against it
        agents.add("domain_generator", py(COLOUR_DOMAIN))
        agents.add("initial_state_generator", tool_reply("ask_user", questions=QUESTIONS))
        agents.add("critic", ok())
        r2 = data(await client.call_tool("missing_or_incorrect_fluent", {
            "workspace": ws, "fluent_name": "color", "fluent_description": "block colours"}))
        assert r2["decision"] == "needs_input" and r2["version"] == 2 and len(r2["questions"]) == 3
        assert "+color = Fluent" in r2["diff"]
    assert agents.remaining() == {}


async def test_without_backend_tools_answer_llm_not_configured(settings, monkeypatch):
    for var in ("TAPAS_LLM_PROVIDER", "TAPAS_LLM_MODEL"):
        monkeypatch.delenv(var, raising=False)
    mcp = build_server(settings, llm=LLMServices(env={}))
    async with Client(mcp) as client:
        res = await client.call_tool("plan_task", {"domain_description": "x", "initial_state_description": "y",
                                                   "goal_description": "z"})
        assert res.is_error
        err = data(res)["error"]
        assert err["code"] == "llm_not_configured" and "code" in err["hint"]
        res2 = await client.call_tool("action_modification", {"workspace": "ws-aaaaaaaaaaaaaaaa", "action_name": "stack",
                                                              "change_description": "x"})
        assert res2.is_error and data(res2)["error"]["code"] == "llm_not_configured"


async def test_declined_elicitation_falls_back_to_needs_input(settings):
    agents = figure1_agents()
    declined = []

    async def elicit(context, params):
        declined.append(params.message)
        return ElicitResult(action="decline")

    async with Client(llm_server(settings, agents), mode="legacy", elicitation_callback=elicit) as client:
        out = data(await client.call_tool("plan_task", {"domain_description": BW_NL,
                                                        "initial_state_description": BW_INIT_NL,
                                                        "goal_description": GOAL_NL}))
    assert len(declined) == 1 and out["status"] == "needs_input" and len(out["questions"]) == 3
    assert out["versions"] == {"domain": 2, "initial_state": 1}  # nothing assumed, nothing half-written
    assert agents.remaining() == {}


async def test_sampling_provider_uses_the_clients_model_on_legacy_connections(settings):
    from mcp_types import CreateMessageResult, TextContent

    seen: list[str] = []

    async def sample(context, params):  # the client's "model": scripted by the asking agent
        system = params.system_prompt or ""
        seen.append("critic" if "Critic" in system[:200] else "domain_generator")
        text = ok() if seen[-1] == "critic" else py(BLOCKSWORLD_DOMAIN)
        return CreateMessageResult(role="assistant", content=TextContent(type="text", text=text), model="client-llm")

    mcp = build_server(settings, llm=LLMServices(env={"TAPAS_LLM_PROVIDER": "sampling"}))
    async with Client(mcp, mode="legacy", sampling_callback=sample) as client:
        out = data(await client.call_tool("generate_domain", {"description": BW_NL}))
        assert out["accepted"] and out["llm_usage"]["calls"] == 2 and seen == ["domain_generator", "critic"]
    async with Client(mcp) as client:  # 2026-07-28: no back-channel, a clear structured error
        res = await client.call_tool("plan_task", {"domain_description": BW_NL, "initial_state_description": "x",
                                                   "goal_description": "y"})
        err = data(res)["error"]
        assert res.is_error and err["code"] == "llm_unavailable" and "sampling" in err["message"]


async def test_adaptation_tool_whose_target_asks_first_is_applied_in_one_modern_call(settings):
    from tests.agents.test_resume import B4_INIT, WHERE

    agents = Agents(domain_generator=[py(BLOCKSWORLD_DOMAIN)], critic=[ok(), ok()],
                    initial_state_generator=[py(BLOCKSWORLD_INIT), tool_reply("ask_user", questions=WHERE),
                                             py(B4_INIT)])
    asked = []

    async def elicit(context, params):
        asked.append(params.message)
        return ElicitResult(action="accept", content={"b4_place": "on the table"})

    async with Client(llm_server(settings, agents), elicitation_callback=elicit) as client:
        ws = data(await client.call_tool("generate_domain", {"description": BW_NL}))["workspace"]
        assert data(await client.call_tool("generate_initial_state", {"description": BW_INIT_NL,
                                                                      "workspace": ws}))["accepted"]
        agents.add("critic", ok())
        out = data(await client.call_tool("missing_objects", {"workspace": ws, "object_type": "Block",
                                                              "object_description": "a fourth block b4"}))
    assert out["decision"] == "applied" and out["version"] == 2 and len(asked) == 1, out
    assert "+b4 = Object" in out["diff"] and out["questions"] == []
    msgs = agents("initial_state_generator").requests[-1].messages
    assert "missing_objects" in msgs[1].content and "on the table" in msgs[-1].content
    assert agents.remaining() == {}
