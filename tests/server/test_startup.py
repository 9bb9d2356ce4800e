"""Fast start: the server module imports no heavy library, ``lazy_tools`` registers the tools in the
background (``tools/list`` and ``tools/call`` wait for them), a failed registration is an error, not
a hang. The start-up time itself is a benchmark (``tapas-mcp bench startup``), not a unit test."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from mcp import Client
from mcp.shared.exceptions import MCPError

from tapas_mcp.server import build_server
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

pytestmark = pytest.mark.anyio

HEAVY = ("chromadb", "unified_planning", "pybullet", "numpy", "matplotlib", "onnxruntime", "PIL")


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _modules_after(code: str) -> list[str]:
    probe = (f"{code}\nimport json, sys\n"
             "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
             f"{HEAVY!r} or m.startswith('tapas_mcp.'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_server_imports_no_heavy_library():
    loaded = _modules_after("import tapas_mcp.server.app")
    assert not [m for m in loaded if m.split(".")[0] in HEAVY], loaded


def test_a_lazy_server_is_built_without_its_tools_modules(tmp_path):
    loaded = _modules_after(
        "from tapas_mcp.config import load_settings\nfrom tapas_mcp.server import build_server\n"
        f"build_server(load_settings(env={{}}, home={str(tmp_path)!r}), lazy_tools=True)")
    assert not [m for m in loaded if m.split(".")[0] in HEAVY], loaded
    for late in ("tapas_mcp.server.tools_model", "tapas_mcp.ops.llm", "tapas_mcp.agents", "tapas_mcp.memory.store"):
        assert late not in loaded, late


async def test_lazy_tools_are_listed_and_called_like_eager_ones(settings):
    async with Client(build_server(settings)) as client:
        eager = {t.name: t for t in (await client.list_tools()).tools}
    async with Client(build_server(settings, warm=True, lazy_tools=True)) as client:
        lazy = {t.name: t for t in (await client.list_tools()).tools}
        res = await client.call_tool("solve", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM})
        assert not res.is_error and res.structured_content["result"]["status"] == "solved"
        assert [p.name for p in (await client.list_prompts()).prompts]
    assert set(lazy) == set(eager) and len(lazy) >= 21
    assert all(lazy[n].output_schema == eager[n].output_schema for n in eager)


async def test_a_failed_tool_registration_answers_an_error(settings):
    server = build_server(settings, lazy_tools=True)

    def broken() -> None:
        raise RuntimeError("no tools today")

    server.defer_tools(broken)
    async with Client(server) as client:
        with pytest.raises(MCPError, match="no tools today"):
            await client.list_tools()
        assert (await client.list_prompts()).prompts  # the rest of the server still answers
        uris = {str(r.uri) for r in (await client.list_resources()).resources}  # resources wait, then answer
        assert "tapas://workspaces" in uris and "tapas://memory" not in uris
