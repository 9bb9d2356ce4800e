"""The memory MCP tools over a real in-process MCP client (tools_memory.register on a bare server)."""

from __future__ import annotations

import json

import pytest
from mcp import Client
from mcp.server import MCPServer

from tapas_mcp.config import load_settings
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server import tools_memory

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _data(result) -> dict:
    return result.structured_content if result.structured_content is not None else json.loads(result.content[0].text)


@pytest.fixture()
def server(tmp_path):
    settings = load_settings(env={}, home=str(tmp_path / "home"))

    rt = Runtime(settings=settings, store=None, pool=None)  # the memory tools need only its memory store
    mcp = MCPServer(name="memory-test")
    tools_memory.register(mcp, lambda: rt)
    return mcp


async def test_store_recall_forget_and_resource(server):
    async with Client(server) as client:
        tools = {t.name: t for t in (await client.list_tools()).tools}
        assert {"store_memory", "recall_memory", "forget_memory"} <= set(tools)
        assert tools["recall_memory"].output_schema is not None and tools["recall_memory"].annotations.read_only_hint
        stored = _data(await client.call_tool("store_memory", {
            "summary": "for problems involving the fridge, append a goal to close the fridge",
            "details": "(not (is_open fridge))", "scope": "goal_generator"}))
        mid = stored["id"]
        assert stored["count"] == 1 and stored["mode"] == "embedded"
        rec = _data(await client.call_tool("recall_memory", {"query": "Put the salmon in the fridge and heat the pie", "k": 3}))
        assert rec["retrieved"] == 1 and rec["memories"][0]["entry"]["id"] == mid and rec["memories"][0]["score"] > rec["threshold"]
        other = _data(await client.call_tool("recall_memory", {"query": "stack block a on block b"}))
        assert other["retrieved"] == 0 and other["memories"][0]["above_threshold"] is False  # shown, with its score
        listing = json.loads((await client.read_resource("tapas://memory")).contents[0].text)
        assert [m["id"] for m in listing["memories"]] == [mid]
        gone = _data(await client.call_tool("forget_memory", {"id": mid}))
        assert gone["forgotten"]["summary"].startswith("for problems involving the fridge") and gone["count"] == 0
        again = await client.call_tool("forget_memory", {"id": mid})
        assert again.is_error and _data(again)["error"]["code"] == "not_found"
        empty = await client.call_tool("store_memory", {"summary": "   "})
        assert empty.is_error and _data(empty)["error"]["code"] == "invalid_input"


async def test_registers_on_the_real_server(tmp_path):
    from tapas_mcp.server import build_server

    settings = load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1)
    mcp = build_server(settings)
    async with Client(mcp) as client:
        names = {t.name for t in (await client.list_tools()).tools}
        assert {"store_memory", "recall_memory", "forget_memory", "solve"} <= names
        bad = await client.call_tool("recall_memory", {"query": "x", "bogus": 1})
        assert bad.is_error and _data(bad)["error"]["code"] == "invalid_input"
        ok = _data(await client.call_tool("store_memory", {"summary": "when stacking blocks, build from the bottom up"}))
        assert ok["count"] == 1
