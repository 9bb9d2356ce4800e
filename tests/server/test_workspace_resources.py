"""``get_workspace.resources`` lists every workspace resource that can be read now."""

from __future__ import annotations

import pytest
from mcp import Client

from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_GOAL, BLOCKSWORLD_INIT

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"



async def test_get_workspace_lists_the_instructions_once_there_is_a_solved_plan(server):
    async with Client(server) as client:
        ws = (await client.call_tool("generate_domain", {"code": BLOCKSWORLD_DOMAIN})).structured_content["workspace"]
        await client.call_tool("generate_initial_state", {"workspace": ws, "code": BLOCKSWORLD_INIT})
        await client.call_tool("generate_goal", {"workspace": ws, "code": BLOCKSWORLD_GOAL})

        async def names() -> set[str]:
            view = (await client.call_tool("get_workspace", {"workspace": ws})).structured_content
            return {uri.removeprefix(f"tapas://workspaces/{ws}/") for uri in view["resources"]}

        assert "instructions" not in await names() and "plan" not in await names()
        assert (await client.call_tool("solve", {"workspace": ws})).structured_content["result"]["status"] == "solved"
        assert {"plan", "instructions"} <= await names()
        await client.call_tool("translate_plan", {"workspace": ws, "use_llm": False})
        listed = await names()
        assert "instructions" in listed and "storyboard.png" not in listed
        for name in listed:  # every listed resource can be read
            read = await client.read_resource(f"tapas://workspaces/{ws}/{name}")
            assert read.contents, name


def test_get_workspace_lists_a_saved_storyboard(settings):
    import numpy as np

    from tapas_mcp.ops import planning_ops
    from tapas_mcp.ops.runtime import Runtime
    from tapas_mcp.ops.storyboard import save_storyboard
    from tapas_mcp.world.png import encode_png

    rt = Runtime.open(settings)
    try:
        ws = rt.store.create("storyboard").id
        assert not [u for u in planning_ops.view(rt, ws).resources if u.endswith("/storyboard.png")]
        save_storyboard(rt, ws, encode_png(np.zeros((2, 2, 3), dtype=np.uint8)))
        assert f"tapas://workspaces/{ws}/storyboard.png" in planning_ops.view(rt, ws).resources
    finally:
        rt.close()
