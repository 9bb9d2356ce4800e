"""The world tools over a real MCP client (in-process server with only these tools)."""

from __future__ import annotations

import base64
import json

import pytest
from mcp import Client
from mcp.server import MCPServer

from tapas_mcp.server.tools_world import register

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture()
def server(wm):
    mcp = MCPServer(name="world-test")
    register(mcp, lambda: wm)
    return mcp


async def test_world_tools(server):
    async with Client(server) as client:
        tools = {t.name: t for t in (await client.list_tools()).tools}
        assert {"execute_skill", "get_world_state", "reset_world", "list_skills"} <= set(tools)
        for t in tools.values():
            assert t.description and t.output_schema is not None and t.annotations is not None
        res = await client.call_tool("reset_world", {"world": "tabletop", "scenario": "sizes", "seed": 0})
        assert not res.is_error and "(on-table red)" in res.structured_content["facts"]
        res = await client.call_tool("execute_skill", {"world": "tabletop", "skill": "pick", "args": {"block": "red"},
                                                       "image": True})
        assert not res.is_error and res.structured_content["success"] is True
        img = [c for c in res.content if c.type == "image"]
        assert img and base64.b64decode(img[0].data).startswith(b"\x89PNG")
        res = await client.call_tool("execute_skill", {"world": "tabletop", "skill": "pick", "args": ["green"]})
        assert not res.is_error and res.structured_content["error"] == "hand_full"
        res = await client.call_tool("get_world_state", {"world": "tabletop"})
        assert "(holding red)" in res.structured_content["facts"]
        res = await client.call_tool("list_skills", {"world": "kitchen"})
        assert "walk_to" in {s["name"] for s in res.structured_content["skills"]}
        res = await client.call_tool("reset_world", {"world": "kitchen", "scenario": "moon"})
        assert res.is_error and res.structured_content is None and json.loads(res.content[0].text)["error"]["code"] == "bad_args"
