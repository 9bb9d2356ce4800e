"""Issue 21: in plan_task a model without a plan goes to the solver-debugger. A timeout carries its
explanation (what was tried, the relaxed-reachability verdict, the grounded size, a hint) as the
failure text, and the debugger's fix is applied and solved again.

The timeout is real (a planner run in a 3 s budget, and the real explanation job); the generators
and the debugger are scripted: the debugger records the failure text it was given and rewrites the
code part it is shown."""

from __future__ import annotations

from pathlib import Path

import pytest

from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend, ToolCall
from tapas_mcp.ops import llm as llm_ops
from tapas_mcp.planning import api
from tests.agents import fifteen_puzzle
from tests.agents.conftest import Agents, ok, py

pytestmark = pytest.mark.anyio

EXAMPLES = Path(__file__).resolve().parents[2] / "resources" / "examples"
DOMAIN = (EXAMPLES / "domain.py").read_text()
INIT = (EXAMPLES / "initial_state.py").read_text()
GOAL = (EXAMPLES / "goal.py").read_text()
EFFECT = "drop.add_effect(package_at(p, l), True)\n"
BROKEN = DOMAIN.replace(EFFECT, "")
TASK = ("A robot carries packages between locations.", "The robot and the package are in room a.",
        "The package is in room b.")


PUZZLE = {"domain": fifteen_puzzle.DOMAIN, "init_broken": fifteen_puzzle.INIT_BROKEN,
          "init_fixed": fifteen_puzzle.INIT_FIXED, "goal": fifteen_puzzle.GOAL}
PUZZLE_TASK = ("The 15-puzzle on a 4x4 board.", "Tiles in order, tiles 14 and 15 swapped, the blank last.",
               "All tiles in order, the blank in the last cell.")


def debugger(seen: list[str], stage: str, fix):
    """A scripted debugger that records the failure text and proposes ``fix(code of stage)``."""

    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        seen.append(prompt)
        block = prompt.split(f"### part `{stage}`\n```python\n", 1)[1].split("\n```", 1)[0]
        code = "\n".join(ln.split(" | ", 1)[1] if " | " in ln else "" for ln in block.splitlines()) + "\n"
        return LLMResponse(tool_calls=[ToolCall(id="f1", name="propose_fix", arguments={
            "stage": stage, "code": fix(code), "rationale": "scripted fix", "passages_used": []})])

    return ScriptedBackend(reply)


@pytest.fixture()
def budget_3s(monkeypatch):
    """Every solve of the test gets 3 s (the broken puzzle cannot be solved, nor proven unsolvable, in it)."""
    real, budgets = api.solve_pddl, []

    async def solve(pool, settings, domain, problem, planner="auto", timeout_s=None, **kw):
        budgets.append(timeout_s)
        return await real(pool, settings, domain, problem, planner=planner, timeout_s=3.0, **kw)

    monkeypatch.setattr(api, "solve_pddl", solve)
    return budgets


async def test_a_timeout_goes_to_the_debugger_with_its_explanation_and_the_fix_is_solved(attach, budget_3s):
    # Loyd's swapped 14-15: unsolvable by parity, which neither the relaxation nor 3 s of search can see
    seen: list[str] = []
    agents = Agents(domain_generator=[py(PUZZLE["domain"])], initial_state_generator=[py(PUZZLE["init_broken"])],
                    goal_generator=[py(PUZZLE["goal"])], critic=[ok()] * 3)
    fixed = PUZZLE["init_fixed"]
    agents.backends["debugger"] = debugger(seen, "initial_state", lambda code: fixed if "14, 13" in code else code)
    res = await llm_ops.plan_task(attach(agents, intent_check=False), *PUZZLE_TASK)
    assert len(budget_3s) == 2  # the timeout, then the fix's solve
    assert len(seen) == 1, "the debugger was not called once"
    failure = seen[0]
    # the failure text is the timeout's explanation: what ran, the relaxed verdict, the size, the hint
    assert "planner status: timeout" in failure and "tried: fast-downward timeout after" in failure
    assert "every goal atom is reachable ignoring delete effects" in failure and "ground actions" in failure
    assert "raise timeout_s" in failure and "orientation and ordering constraints" in failure
    assert res.status == "solved" and res.solve.validation.valid and res.solve.length == 2, res.notes
    assert res.debug is not None and res.debug.outcome == "fixed" and res.debug.rounds[0].accepted
    assert res.versions["initial_state"] == 2 and res.debug.rounds[0].stage == "initial_state"
    assert any("solver-debugger after timeout: fixed" in n for n in res.notes), res.notes
    assert res.llm_usage.calls == 7  # three generators, three critics, the debugger: counted in the call's usage
    assert agents.remaining() == {}


def _restore_effect(code: str) -> str:
    return code.replace("drop.add_effect(carrying(r, p), False)\n", "drop.add_effect(carrying(r, p), False)\n" + EFFECT)


def _agents(seen: list[str]) -> Agents:
    agents = Agents(domain_generator=[py(BROKEN)], initial_state_generator=[py(INIT)], goal_generator=[py(GOAL)],
                    critic=[ok()] * 3)
    agents.backends["debugger"] = debugger(seen, "domain", _restore_effect)
    return agents


async def test_an_unsolvable_model_goes_to_the_debugger_too(attach):
    seen: list[str] = []
    res = await llm_ops.plan_task(attach(_agents(seen), intent_check=False), *TASK)
    assert len(seen) == 1 and "planner status: unsolvable" in seen[0] and "package_at(letter, office)" in seen[0]
    assert res.status == "solved" and res.debug.outcome == "fixed" and res.versions["domain"] == 2
    assert EFFECT.strip() in res.debug.rounds[0].diff


async def test_a_solved_model_never_calls_the_debugger(attach):
    agents = Agents(domain_generator=[py(DOMAIN)], initial_state_generator=[py(INIT)], goal_generator=[py(GOAL)],
                    critic=[ok()] * 3)
    res = await llm_ops.plan_task(attach(agents, intent_check=False), *TASK)
    assert res.status == "solved" and res.debug is None and agents.calls("debugger") == 0


@pytest.mark.timeout(300)
def test_the_llmp_bench_sends_a_timeout_to_the_debugger(tmp_path, llmp_dir):
    """termes p05 as the ground truth's UP code in a 2 s budget times out (about 13 s with Fast
    Downward); the scripted debugger lowers the 5-block tower to 1 block, which solves: the record
    says so (and the plan, right for the revised model only, is an invalid plan for the truth)."""
    import json

    from tapas_mcp.bench.llmp.dataset import Dataset
    from tapas_mcp.bench.llmp.script import ground_truth_script
    from tapas_mcp.cli import main as cli_main

    data = Dataset(llmp_dir)
    script = ground_truth_script(data, ["termes"], [5], probe=False)
    goal = script["termes"]["p05"]["goal_generator"].split("```python\n", 1)[1].split("```", 1)[0]
    assert "f_height(o_pos_2_1, o_n5)" in goal
    fix = {"stage": "goal", "code": goal.replace("o_n5", "o_n1"), "rationale": "a lower tower fits the budget",
           "passages_used": []}
    script["termes"]["p05"]["debugger"] = json.dumps(fix)
    path = tmp_path / "script.json"
    path.write_text(json.dumps(script))
    out = tmp_path / "out"
    assert cli_main(["bench", "llmp", "--data", str(llmp_dir), "--domains", "termes", "--problems", "5",
                     "--repetitions", "1", "--scripted", str(path), "--out", str(out), "--quiet", "--no-report",
                     "--timeout", "2"]) == 0
    rec = json.loads((out / "records" / "scripted" / "termes" / "p05-r1.json").read_text())
    dbg = rec["debug"]
    assert dbg["after"] == "timeout" and dbg["outcome"] == "fixed" and dbg["stages"] == ["goal"], rec["reason"]
    assert "planner status: timeout" in dbg["failure"] and "tried: fast-downward timeout" in dbg["failure"]
    assert "every goal atom is reachable ignoring delete effects" in dbg["failure"]
    assert rec["solve_status"] == "solved" and rec["category"] == "invalid_plan"
    assert rec["llm_by_agent"]["debugger"]["calls"] == 1  # the debugger's call counts in the record's usage
    assert rec["llm_calls"] == sum(a["calls"] for a in rec["llm_by_agent"].values())


async def test_a_debugger_that_cannot_run_loses_nothing(attach, monkeypatch):
    from tapas_mcp.errors import TapasError
    from tapas_mcp.ops.runtime import Runtime

    def broken(self):
        raise TapasError("the documentation index cannot be built", code="rag_unavailable")

    monkeypatch.setattr(Runtime, "doc_retriever", broken)
    seen: list[str] = []
    res = await llm_ops.plan_task(attach(_agents(seen), intent_check=False), *TASK)
    assert res.status == "unsolvable" and res.solve.status == "unsolvable" and res.debug is None and not seen
    assert any("could not run (the documentation index cannot be built)" in n for n in res.notes), res.notes
    assert res.versions == {"domain": 1, "initial_state": 1, "goal": 1} and res.plan_id is not None
