"""What submitted code raises comes back readable: an exception's text is capped, with a marker."""

from __future__ import annotations

import pytest
from mcp import Client

from tapas_mcp.planning.model.common import MAX_EXCEPTION_CHARS
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


async def test_an_exception_message_from_submitted_code_is_capped(server):
    code = BLOCKSWORLD_DOMAIN + "\nraise ValueError('x' * 10_000)\n"
    async with Client(server) as client:
        res = await client.call_tool("generate_domain", {"code": code})
    issue = next(i for i in res.structured_content["issues"] if i["exception_type"] == "ValueError")
    cut = 10_000 - MAX_EXCEPTION_CHARS
    assert issue["message"].startswith("ValueError: xxx")
    assert issue["message"].endswith(f"x… [{cut} more characters cut]"), issue["message"][-80:]
    assert len(issue["message"]) < MAX_EXCEPTION_CHARS + 100
    assert issue["line"] is not None  # the rest of the issue is intact
