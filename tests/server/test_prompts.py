"""MCP prompts (data files under resources/prompts/mcp) and argument completion, through a real client."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from mcp import Client
from mcp.shared.exceptions import MCPError
from mcp_types import PromptReference, ResourceTemplateReference

from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN
from tests.server.conftest import data

pytestmark = pytest.mark.anyio

RESOURCES = Path(__file__).resolve().parents[2] / "resources"
PROMPTS = {"plan_a_task", "adapt_domain", "explain_and_execute"}


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _text(result) -> str:
    assert len(result.messages) == 1 and result.messages[0].role == "user"
    return result.messages[0].content.text


async def test_prompts_are_listed_with_arguments(server):
    async with Client(server) as client:
        listed = {p.name: p for p in (await client.list_prompts()).prompts}
    assert PROMPTS <= set(listed)
    assert {p.stem for p in (RESOURCES / "prompts" / "mcp").glob("*.md")} == set(listed)  # data, not code
    args = {name: {a.name: a.required for a in p.arguments} for name, p in listed.items()}
    assert args["plan_a_task"] == {"task": True, "workspace": False}
    assert args["adapt_domain"] == {"workspace": True, "constraint": True}
    assert args["explain_and_execute"] == {"workspace": True, "world": True, "scenario": False}
    for p in listed.values():
        assert p.title and p.description and all(a.description for a in p.arguments)


async def test_plan_a_task_carries_the_conventions_and_the_generic_example(server):
    async with Client(server) as client:
        text = _text(await client.get_prompt("plan_a_task", {"task": "stack the red block on the blue one"}))
        tools = {t.name for t in (await client.list_tools()).tools}
        templates = {t.uri_template for t in (await client.list_resource_templates()).resource_templates}
        resources = {str(r.uri) for r in (await client.list_resources()).resources}
    assert "stack the red block on the blue one" in text
    assert "{{" not in text and "Continue in the existing" not in text  # no workspace given
    for stage in ("domain", "initial_state", "goal"):  # the generic example, verbatim
        assert (RESOURCES / "examples" / f"{stage}.py").read_text().strip() in text
    assert "problem = Problem(" in text and "one namespace" in text.lower()
    # every tool the prompt tells the model to call exists, and so does every resource it names
    called = set(re.findall(r"`(\w+)\(", text))
    assert {"generate_domain", "generate_initial_state", "generate_goal", "solve"} <= called
    assert called <= tools, called - tools
    for uri in re.findall(r"`(tapas://[\w./]+)`", text):
        assert uri in resources, uri


async def test_prompt_arguments_are_filled_in_and_checked(server):
    async with Client(server) as client:
        tools = {t.name for t in (await client.list_tools()).tools}
        adapt = _text(await client.get_prompt("adapt_domain", {"workspace": "ws-0123456789abcdef",
                                                               "constraint": "only on a larger block"}))
        assert "only on a larger block" in adapt and "tapas://workspaces/ws-0123456789abcdef/domain.py" in adapt
        assert "base_version" in adapt and set(re.findall(r"`(\w+)\(", adapt)) <= tools
        run = _text(await client.get_prompt("explain_and_execute", {"workspace": "ws-0123456789abcdef",
                                                                    "world": "kitchen", "scenario": "on_table"}))
        assert 'execute_plan(workspace="ws-0123456789abcdef", world="kitchen", scenario="on_table")' in run
        assert {"translate_plan", "execute_plan"} <= set(re.findall(r"`(\w+)\(", run)) <= tools
        plain = _text(await client.get_prompt("explain_and_execute", {"workspace": "ws-1", "world": "tabletop"}))
        assert 'execute_plan(workspace="ws-1", world="tabletop")' in plain
        cont = _text(await client.get_prompt("plan_a_task", {"task": "t", "workspace": "ws-1"}))
        assert "Continue in the existing workspace `ws-1`" in cont and ', workspace="ws-1"' in cont
        with pytest.raises(MCPError, match="constraint"):
            await client.get_prompt("adapt_domain", {"workspace": "ws-1"})
        with pytest.raises(MCPError, match="bogus"):
            await client.get_prompt("plan_a_task", {"task": "t", "bogus": "x"})


async def test_workspace_and_world_arguments_complete(server):
    async with Client(server) as client:
        empty = await client.complete(PromptReference(type="ref/prompt", name="adapt_domain"),
                                      {"name": "workspace", "value": ""})
        assert empty.completion.values == []
        first = data(await client.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN}))["workspace"]
        second = data(await client.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN}))["workspace"]
        got = await client.complete(PromptReference(type="ref/prompt", name="adapt_domain"),
                                    {"name": "workspace", "value": "ws-"})
        assert got.completion.values == [second, first] and got.completion.total == 2  # most recent first
        one = await client.complete(PromptReference(type="ref/prompt", name="explain_and_execute"),
                                    {"name": "workspace", "value": first})
        assert one.completion.values == [first]
        world = await client.complete(PromptReference(type="ref/prompt", name="explain_and_execute"),
                                      {"name": "world", "value": "k"})
        assert world.completion.values == ["kitchen"]
        res = await client.complete(ResourceTemplateReference(type="ref/resource",
                                                              uri="tapas://workspaces/{workspace}/domain.py"),
                                    {"name": "workspace", "value": ""})
        assert set(res.completion.values) == {first, second}
        none = await client.complete(PromptReference(type="ref/prompt", name="plan_a_task"),
                                     {"name": "task", "value": "st"})
        assert none.completion.values == []
