"""The `debug` tool over MCP: an unsolvable UP model is fixed by the debugger (scripted LLM) and re-solved."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcp import Client

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend, ToolCall
from tapas_mcp.ops.runtime import LLMServices
from tapas_mcp.server import build_server
from tests.server.conftest import data

pytestmark = pytest.mark.anyio

EXAMPLES = Path(__file__).resolve().parents[2] / "resources" / "examples"
BROKEN_LINE = "drop.add_effect(package_at(p, l), True)\n"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _fixer(requests: list[LLMRequest]):
    """Scripted debugger LLM: restores the missing add effect in the domain part it is shown."""

    def reply(req: LLMRequest) -> LLMResponse:
        requests.append(req)
        prompt = req.messages[-1].content
        block = prompt.split("### part `domain`\n```python\n", 1)[1].split("\n```", 1)[0]
        code = "\n".join(ln.split(" | ", 1)[1] if " | " in ln else "" for ln in block.splitlines()) + "\n"
        fixed = code.replace("drop.add_effect(carrying(r, p), False)",
                             "drop.add_effect(carrying(r, p), False)\n" + BROKEN_LINE.rstrip("\n"))
        args = {"stage": "domain", "code": fixed, "rationale": "drop must put the package at the location",
                "passages_used": []}
        return LLMResponse(tool_calls=[ToolCall(id="f1", name="propose_fix", arguments=args)])

    return ScriptedBackend(reply)


async def test_debug_fixes_an_unsolvable_model_and_keeps_history(settings):
    domain = (EXAMPLES / "domain.py").read_text()
    assert BROKEN_LINE in domain
    broken = domain.replace(BROKEN_LINE, "")
    requests: list[LLMRequest] = []
    server = build_server(settings, llm=LLMServices(lambda agent: _fixer(requests), env={}))
    async with Client(server) as client:
        ws = data(await client.call_tool("generate_domain", {"code": broken}))["workspace"]
        for stage, tool in (("initial_state", "generate_initial_state"), ("goal", "generate_goal")):
            r = data(await client.call_tool(tool, {"workspace": ws, "code": (EXAMPLES / f"{stage}.py").read_text()}))
            assert r["accepted"], r
        before = data(await client.call_tool("solve", {"workspace": ws, "debug": False}))["result"]
        assert before["status"] == "unsolvable", before
        res = await client.call_tool("debug", {"workspace": ws})
        out = data(res)
        assert not res.is_error, out
        assert out["outcome"] == "fixed", out
        assert out["solve"]["status"] == "solved" and out["solve"]["validation"]["valid"] is True
        rnd = out["rounds"][0]
        assert rnd["accepted"] and rnd["stage"] == "domain" and rnd["version"] == 2
        assert "+" + BROKEN_LINE.strip() in rnd["diff"].replace("+    ", "+")
        assert rnd["passages"], "the debugger retrieved no documentation"
        prompt = requests[0].messages[-1].content
        assert "## Documentation passages" in prompt
        # the unsolvable model was analysed in the sandbox first: the LLM gets facts, not just "unsolvable"
        assert "package_at(letter, office) is unreachable even ignoring delete effects" in prompt
        assert out["llm_usage"]["calls"] == 1
        history = (await client.read_resource(f"tapas://workspaces/{ws}/history")).contents[0].text
        assert '"author": "debugger"' in history


async def test_debug_without_llm_is_a_clear_error(settings):
    async with Client(build_server(settings, llm=LLMServices(env={}))) as client:
        ws = data(await client.call_tool("generate_domain", {"code": (EXAMPLES / "domain.py").read_text()}))["workspace"]
        r = await client.call_tool("debug", {"workspace": ws})
        assert r.is_error and data(r)["error"]["code"] == "llm_not_configured"


async def test_solve_invokes_the_debugger_on_a_modelling_failure_unless_told_not_to(settings):
    domain = (EXAMPLES / "domain.py").read_text()
    requests: list[LLMRequest] = []
    server = build_server(settings, llm=LLMServices(lambda agent: _fixer(requests), env={}))
    async with Client(server) as client:
        ws = data(await client.call_tool("generate_domain", {"code": domain.replace(BROKEN_LINE, "")}))["workspace"]
        for stage, tool in (("initial_state", "generate_initial_state"), ("goal", "generate_goal")):
            assert data(await client.call_tool(tool, {"workspace": ws,
                                                      "code": (EXAMPLES / f"{stage}.py").read_text()}))["accepted"]
        plain = data(await client.call_tool("solve", {"workspace": ws, "debug": False}))
        assert plain["result"]["status"] == "unsolvable" and plain.get("debug") is None and not requests
        auto = data(await client.call_tool("solve", {"workspace": ws}))
        assert auto["result"]["status"] == "solved" and auto["result"]["validation"]["valid"] is True
        assert auto["debug"]["outcome"] == "fixed" and auto["source_versions"]["domain"] == 2
        assert len(requests) == 1
        plan = (await client.read_resource(f"tapas://workspaces/{ws}/plan")).contents[0].text
        assert "status: solved" in plan


async def test_the_debugger_diagnoses_with_the_requested_planner_and_limits(settings, monkeypatch):
    from tapas_mcp.planning import api

    domain = (EXAMPLES / "domain.py").read_text()
    requests: list[LLMRequest] = []
    server = build_server(settings, llm=LLMServices(lambda agent: _fixer(requests), env={}))
    real = api.solve_pddl
    asked: list[tuple[str, float | None]] = []

    async def recording(pool, settings, domain, problem, planner="auto", timeout_s=None, **kw):
        asked.append((planner, timeout_s))
        return await real(pool, settings, domain, problem, planner=planner, timeout_s=timeout_s, **kw)

    monkeypatch.setattr(api, "solve_pddl", recording)
    analysed: list[str] = []

    async def analysis(*args, **kw):
        analysed.append("unreachable_goals")
        return await real_unreachable(*args, **kw)

    real_unreachable = api.unreachable_goals
    monkeypatch.setattr(api, "unreachable_goals", analysis)
    async with Client(server) as client:
        ws = data(await client.call_tool("generate_domain", {"code": domain.replace(BROKEN_LINE, "")}))["workspace"]
        for stage, tool in (("initial_state", "generate_initial_state"), ("goal", "generate_goal")):
            assert data(await client.call_tool(tool, {"workspace": ws,
                                                      "code": (EXAMPLES / f"{stage}.py").read_text()}))["accepted"]
        out = data(await client.call_tool("solve", {"workspace": ws, "planner": "fast-downward-opt",
                                                    "timeout_s": 17}))
    assert out["debug"]["outcome"] == "fixed" and out["result"]["status"] == "solved", out
    # the failed solve is the first diagnosis (not solved again, its unreachable goals reused): solve, re-diagnosis
    assert asked == [("fast-downward-opt", 17)] * 2 and analysed == []
    assert "fast-downward-opt" in out["result"]["planner"]
