"""The one ``Stage``: its order, agents and upstream, and a wire form that is the plain string."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from tapas_mcp.results import STAGES, CodeIssue, CodePart, Stage
from tapas_mcp.workspaces import CODE_KINDS


def test_order_agents_and_upstream():
    assert [s.value for s in STAGES] == ["domain", "initial_state", "goal"] == list(CODE_KINDS)
    assert [s.agent for s in Stage] == ["domain_generator", "initial_state_generator", "goal_generator"]
    assert Stage.GOAL.upstream == (Stage.DOMAIN, Stage.INITIAL_STATE) and Stage.DOMAIN.upstream == ()
    assert Stage.DOMAIN.downstream == (Stage.INITIAL_STATE, Stage.GOAL) and Stage.GOAL.downstream == ()
    assert Stage.of_agent("initial_state_generator") is Stage.INITIAL_STATE and Stage.of_agent("critic") is None


def test_a_stage_is_its_string_on_the_wire_and_in_text():
    part = CodePart(stage="initial_state", code="x = 1")
    assert part.stage is Stage.INITIAL_STATE and part.stage == "initial_state"
    assert json.loads(part.model_dump_json()) == {"stage": "initial_state", "code": "x = 1"}
    assert f"{part.stage}.py" == "initial_state.py" and CodePart.model_validate_json(part.model_dump_json()) == part
    with pytest.raises(ValidationError):
        CodePart(stage="plan", code="")


def test_the_schema_is_the_inline_enum_clients_saw_before():
    enum = {"enum": ["domain", "initial_state", "goal"], "type": "string"}
    schema = CodePart.model_json_schema()
    assert "$defs" not in schema and schema["properties"]["stage"] == {**enum, "title": "Stage"}
    part = CodeIssue.model_json_schema()["properties"]["part"]
    assert part["anyOf"] == [enum, {"const": "combined", "type": "string"}]
    assert CodeIssue(part="combined", kind="syntax", message="m").part == "combined"
