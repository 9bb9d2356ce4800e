"""Debugger scenarios: planted UP mistakes fixed from a retrieved passage (scripted LLM), verified in-process."""

from __future__ import annotations

from pathlib import Path

import pytest

from tapas_mcp.agents.debugger import Failure, describe_failure, failure_query, propose_fix, relaxed_unreachable_goals
from tapas_mcp.llm import LLMRequest, LLMResponse, ScriptedBackend, ToolCall
from tapas_mcp.planning.model import exec_parts
from tapas_mcp.planning.model.common import blocking_issues
from tapas_mcp.results import CodePart, SolveResult, ValidationResult

EXAMPLES = Path(__file__).resolve().parents[2] / "resources" / "examples"
DOMAIN = (EXAMPLES / "domain.py").read_text()
INIT = (EXAMPLES / "initial_state.py").read_text()
GOAL = (EXAMPLES / "goal.py").read_text()


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _parts(domain: str) -> list[CodePart]:
    return [CodePart(stage="domain", code=domain), CodePart(stage="initial_state", code=INIT), CodePart(stage="goal", code=GOAL)]


def _code_of(req: LLMRequest, stage: str) -> str:
    """Recover a part's code from the numbered listing in the debugger prompt."""
    text = req.messages[-1].content
    block = text.split(f"### part `{stage}`\n```python\n", 1)[1].split("\n```", 1)[0]
    return "\n".join(line.split(" | ", 1)[1] if " | " in line else "" for line in block.splitlines()) + "\n"


def _fixer(passage_id: str, fix):
    """A scripted LLM that can only fix the code when ``passage_id`` was retrieved into its prompt."""

    def reply(req: LLMRequest) -> LLMResponse:
        prompt = req.messages[-1].content
        assert req.tool_choice == "propose_fix" and "## Documentation passages" in prompt
        if f"[{passage_id}]" not in prompt:
            return LLMResponse(text="I cannot tell what is wrong.")
        code = fix(_code_of(req, "domain"))
        args = {"stage": "domain", "code": code, "rationale": f"applied {passage_id}", "passages_used": [passage_id]}
        return LLMResponse(tool_calls=[ToolCall(id="fix1", name="propose_fix", arguments=args)])

    return ScriptedBackend(reply)


def _build(parts, ns=None):
    return exec_parts(parts, "goal", namespace=ns)


@pytest.mark.anyio
async def test_parameter_by_index_is_fixed_from_the_cookbook(retriever):
    broken = DOMAIN.replace('move.parameter("r")', "move.parameter(0)")
    before = _build(_parts(broken))
    assert not before.ok and "has no parameter '0'" in before.issues[0].message
    llm = _fixer("cookbook:param-by-index", lambda code: code.replace("move.parameter(0)", 'move.parameter("r")'))
    prop = await propose_fix(_parts(broken), Failure(issues=before.issues), llm, retriever)
    assert prop.ok and prop.stage == "domain", prop.error
    assert "-r, frm, to = move.parameter(0)" in prop.diff and '+r, frm, to = move.parameter("r")' in prop.diff
    cited = [p.id for p in prop.passages if p.cited]
    assert cited == ["cookbook:param-by-index"] and prop.rationale
    after = _build(prop.parts)
    assert after.ok and not blocking_issues(after.issues)


@pytest.mark.anyio
async def test_missing_add_fluent_is_fixed(retriever):
    broken = DOMAIN.replace("problem.add_fluent(hand_free, default_initial_value=False)\n", "")
    before = _build(_parts(broken))
    assert not before.ok and any("never added to the problem" in i.message for i in before.issues)
    llm = _fixer(
        "cookbook:missing-add-fluent",
        lambda code: code.replace("problem.add_action(move)", "problem.add_fluent(hand_free, default_initial_value=False)\nproblem.add_action(move)"),
    )
    prop = await propose_fix(_parts(broken), Failure.from_build(before), llm, retriever)
    assert prop.ok, prop.error
    assert _build(prop.parts).ok


@pytest.mark.anyio
async def test_unsolvable_gets_relaxed_facts_and_a_fix(retriever):
    from tapas_mcp.planning.solver import solve_problem

    broken = DOMAIN.replace("drop.add_effect(package_at(p, l), True)\n", "")
    ns: dict = {}
    assert _build(_parts(broken), ns).ok  # the model is well-formed ...
    unreachable = relaxed_unreachable_goals(ns["problem"])
    assert unreachable == ["package_at(letter, office)", "package_at(parcel, depot)"]  # ... but these goals cannot be reached
    failure = Failure.from_solve(SolveResult(status="unsolvable", planner="fast-downward", message="no plan exists"), ns["problem"])
    assert len(failure.facts) == 2 and "package_at(letter, office)" in failure.facts[0]
    assert "unreachable" in failure_query(failure) and "planner status: unsolvable" in describe_failure(failure)
    llm = _fixer(
        "cookbook:unsolvable-goal-unreachable",
        lambda code: code.replace("drop.add_effect(carrying(r, p), False)", "drop.add_effect(carrying(r, p), False)\ndrop.add_effect(package_at(p, l), True)"),
    )
    prop = await propose_fix(_parts(broken), failure, llm, retriever)
    assert prop.ok, prop.error
    ns2: dict = {}
    assert _build(prop.parts, ns2).ok
    assert relaxed_unreachable_goals(ns2["problem"]) == []
    res = solve_problem(ns2["problem"], planner="auto", timeout_s=30)
    assert res.status == "solved" and res.validation is not None and res.validation.valid


@pytest.mark.anyio
async def test_validation_failure_query_and_llm_failures_are_data(retriever):
    f = Failure(validation=ValidationResult(valid=False, validator="up", reason="step 2 drop(rob, letter, office) is not applicable", failed_step=2))
    assert "plan validation failed" in failure_query(f)
    hits = retriever.search(failure_query(f), k=3)
    assert "cookbook:plan-validation-failed" in [h.id for h in hits]
    boom = await propose_fix(_parts(DOMAIN), f, ScriptedBackend([RuntimeError("down")]), retriever)
    assert not boom.ok and "down" in boom.error.message and boom.passages
    silent = await propose_fix(_parts(DOMAIN), f, ScriptedBackend(["no idea"]), retriever)
    assert not silent.ok and silent.error.code == "debugger_no_fix"
    same = await propose_fix(_parts(DOMAIN), f, ScriptedBackend([{"tool_calls": [{"name": "propose_fix", "arguments": {"stage": "domain", "code": DOMAIN, "rationale": "x"}}]}]), None)
    assert not same.ok and same.error.code == "debugger_no_change" and same.passages == []
