"""Questions in both protocol eras over real stdio and HTTP (`python -m tapas_mcp serve [--http]`,
the scripted LLM provider from script files): a 2026-07-28 client with an elicitation callback gets the Initial State
Generator's question inline (MRTR) and plan_task finishes in one call; a 2025-11-25 client without
elicitation gets needs_input and finishes with `answers`. Scripted replies: wiring, not capability."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest
from mcp import Client, StdioServerParameters
from mcp_types import ElicitResult

from tapas_mcp.llm import tool_reply
from tests.agents.conftest import ok, py
from tests.agents.scenarios import BW_INIT_NL, BW_NL, COLOUR_DOMAIN, COLOUR_INIT
from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT
from tests.server.conftest import data
from tests.server.test_llm_tools import ANSWERS, GOAL_NL, QUESTIONS

pytestmark = pytest.mark.anyio

SCRIPTS = {
    "domain_generator": [py(BLOCKSWORLD_DOMAIN), py(COLOUR_DOMAIN)],
    "initial_state_generator": [py(BLOCKSWORLD_INIT), tool_reply("ask_user", questions=QUESTIONS), py(COLOUR_INIT)],
    "goal_generator": [tool_reply("missing_or_incorrect_fluent", fluent_name="color",
                                  fluent_description="the colour of each block"),
                       py("problem.add_goal(on(b3, b1))\n")],
    "critic": [ok()] * 5,
    "intent_checker": ['{"score": 0.95, "violated": [], "feedback": "ok"}'],
}


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _env(tmp_path, runs: int = 1) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(tmp_path / "home"), "TAPAS_SANDBOX_WORKERS": "1",
                "TAPAS_LLM_PROVIDER": "scripted", "TAPAS_LLM_MODEL": "scripted"})
    for agent, replies in SCRIPTS.items():
        path = tmp_path / f"{agent}.json"
        path.write_text(json.dumps(replies * runs))
        env[f"TAPAS_LLM_{agent.upper()}_SCRIPT"] = str(path)
    return env


def _server(tmp_path) -> StdioServerParameters:
    return StdioServerParameters(command=sys.executable, args=["-m", "tapas_mcp", "serve"], env=_env(tmp_path))


PLAN = {"domain_description": BW_NL, "initial_state_description": BW_INIT_NL, "goal_description": GOAL_NL}


async def _modern(target) -> None:
    asked = []

    async def elicit(context, params):
        asked.append(params.message)
        return ElicitResult(action="accept", content=ANSWERS)

    async with Client(target, elicitation_callback=elicit) as client:
        assert client.protocol_version == "2026-07-28"
        out = data(await client.call_tool("plan_task", PLAN))
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out
    assert len(asked) == 1 and "What colour is block b1?" in asked[0]
    assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]  # the retry continued, nothing redone


async def _legacy(target) -> None:
    async with Client(target, mode="legacy") as client:
        first = data(await client.call_tool("plan_task", PLAN))
        assert first["status"] == "needs_input" and [q["id"] for q in first["questions"]] == list(ANSWERS)
        out = data(await client.call_tool("plan_task", {"workspace": first["workspace"], "answers": ANSWERS,
                                                        "resume": first["resume"]}))
    assert out["status"] == "solved" and out["solve"]["validation"]["valid"] is True, out
    assert [s["stage"] for s in out["stages"]] == ["initial_state", "goal"]
    assert first["llm_usage"]["calls"] + out["llm_usage"]["calls"] == 13  # 12 + the plan-intent check
    assert out["intent_check"]["verdict"] == "satisfied"


async def test_stdio_modern_client_answers_inline_and_plan_task_finishes_in_one_call(tmp_path):
    await _modern(_server(tmp_path))


async def test_stdio_legacy_client_without_elicitation_gets_needs_input_then_answers(tmp_path):
    await _legacy(_server(tmp_path))


async def test_http_both_eras(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp", "serve", "--http", "--port", str(port)],
                            env=_env(tmp_path, runs=2), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None, "the HTTP server did not start"
                time.sleep(0.2)
        url = f"http://127.0.0.1:{port}/mcp"
        await _modern(url)
        await _legacy(url)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
