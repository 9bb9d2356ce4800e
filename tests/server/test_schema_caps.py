"""The size limits the tool schemas publish are the configured caps (``max_code_bytes``,
``max_pddl_bytes``): one source, enforced by the server in bytes with a clear error."""

from __future__ import annotations

import pytest
from mcp import Client

from tapas_mcp.config import load_settings
from tapas_mcp.ops.models import ToolError
from tapas_mcp.server import build_server
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"



def _caps(tools: dict) -> dict[tuple[str, str], int]:
    return {(name, arg): spec["maxLength"] for name, tool in tools.items()
            for arg, spec in tool.input_schema["properties"].items()
            if arg == "code" or arg.endswith("_pddl")}


async def test_schema_length_limits_are_the_configured_caps(tmp_path):
    for code_cap, pddl_cap in ((None, None), (1234, 5678)):
        overrides = {"max_code_bytes": code_cap, "max_pddl_bytes": pddl_cap} if code_cap else {}
        settings = load_settings(env={}, home=str(tmp_path / f"h{code_cap}"), sandbox_workers=1, **overrides)
        async with Client(build_server(settings)) as client:
            tools = {t.name: t for t in (await client.list_tools()).tools}
            caps = _caps(tools)
            assert {k for k in caps if k[1] == "code"} == {("generate_domain", "code"),
                                                          ("generate_initial_state", "code"), ("generate_goal", "code")}
            assert {n for n, a in caps if a.endswith("_pddl")} == {"load_pddl", "solve", "validate_plan"}
            for (name, arg), limit in caps.items():
                want = settings.max_code_bytes if arg == "code" else settings.max_pddl_bytes
                assert limit == want, (name, arg, limit, want)
            if code_cap:
                # one byte over the configured cap: the server's clear error (the cap is in bytes)
                res = await client.call_tool("generate_domain", {"code": "#" * (code_cap + 1)})
                err = ToolError.model_validate_json(res.content[0].text).error
                assert res.is_error and err.code == "invalid_input" and f"the limit is {code_cap}" in err.message
                res = await client.call_tool("load_pddl", {"domain_pddl": ";" * (pddl_cap + 1)})
                err = ToolError.model_validate_json(res.content[0].text).error
                assert res.is_error and err.code == "invalid_input" and f"the limit is {pddl_cap}" in err.message
    assert settings.max_code_bytes == 1234  # the second round used the overrides


async def test_a_raised_code_cap_is_the_gates_cap_too(tmp_path):
    """A part larger than the default cap but within a raised one is checked, not refused for its size."""
    settings = load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1, max_code_bytes=400_000)
    code = BLOCKSWORLD_DOMAIN + "\n" + ("# padding\n" * 25_000)  # ~250 KB
    async with Client(build_server(settings)) as client:
        res = await client.call_tool("generate_domain", {"code": code})
    assert not res.is_error, res.content[0].text[:500]
    assert res.structured_content["accepted"] is True
