"""The planner table (tapas_mcp.planning.planners): one row per planner, read by _up, solver, portfolio
and the solve tool's planner argument."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from tapas_mcp.planning import planners, portfolio
from tapas_mcp.planning._up import make_engine, quiet_env
from tapas_mcp.planning.pddl_io import parse_pddl

from test_pddl_io import BW_DOMAIN, BW_PROBLEM

PACKAGE = Path(__file__).resolve().parents[2] / "tapas_mcp"


def test_rows_are_frozen_unique_and_their_engines_are_installed():
    env = quiet_env()
    assert len(set(planners.NAMES)) == len(planners.PLANNERS) == 5
    for row in planners.PLANNERS:
        with pytest.raises(dataclasses.FrozenInstanceError):
            row.name = "x"  # type: ignore[misc]
        with pytest.raises(TypeError):
            row.params["x"] = "y"  # type: ignore[index]
        assert row.engine in env.factory.engines, row
        assert row.kinds <= {"classical", "numeric", "temporal"} and row.kinds
    assert [p.name for p in planners.PLANNERS if p.classical_only] == ["fast-downward", "fast-downward-opt",
                                                                         "fast-downward-hmax"]
    assert [p.name for p in planners.PLANNERS if p.optimal] == ["fast-downward-opt"]
    assert [p.name for p in planners.PLANNERS if not p.honours_timeout] == ["tamer"]
    with pytest.raises(KeyError):
        planners.get("lama")


def test_make_engine_builds_each_row_with_its_params_without_the_factory_credits(monkeypatch):
    from unified_planning.engines.factory import Factory

    def no_credits(*a, **k):  # inspect.stack() there costs ~90 ms in each fresh sandbox child
        raise AssertionError("make_engine went through the factory's credits step")

    monkeypatch.setattr(Factory, "_print_credits", no_credits)
    problem = parse_pddl(BW_DOMAIN, BW_PROBLEM)
    for row in planners.PLANNERS:
        with make_engine(problem, row.name) as engine:
            assert type(engine) is problem.environment.factory.engine(row.engine)
            assert engine.error_on_failed_checks is False
            if row.name == "fast-downward-hmax":
                assert engine._fd_search_config == planners.HMAX_SEARCH
    with make_engine(problem, "fast-downward-hmax", fast_downward_search_config="astar(blind())") as engine:
        assert engine._fd_search_config == "astar(blind())"  # an explicit parameter overrides the row's


def test_the_schedule_and_the_solve_tool_take_their_names_from_the_table():
    from tapas_mcp.ops import planning_ops
    from tapas_mcp.server import tools_model

    assert planning_ops.PLANNER_CHOICES == ("auto", *planners.NAMES)
    literal = typing.get_args(tools_model.PlannerArg)[0]
    assert typing.get_args(literal) == planning_ops.PLANNER_CHOICES
    assert f"raced after {portfolio.stagger_s():g} s by fast-downward-hmax" in planning_ops.PLANNER_HELP
    for slots in portfolio.SCHEDULE.values():
        assert all(s.planner == "auto" or planners.known(s.planner) for s in slots)
    with pytest.raises(ValueError, match="not in the planner table"):
        portfolio.Slot("lama")


def test_no_second_planner_list_in_the_package():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for name in ("ENGINE_NAMES", "ENGINE_PARAMS", "_FAST_DOWNWARD", "_OPTIMAL ="):
            if name in text:
                offenders.append(f"{path.relative_to(PACKAGE)}: {name}")
        if path.name != "planners.py" and '"fast-downward-opt"' in text:
            offenders.append(f"{path.relative_to(PACKAGE)}: lists planner names")
    assert offenders == []


def test_pddl_planners_read_their_plans_with_one_shared_reader(monkeypatch):
    from unified_planning.io import PDDLReader

    from tapas_mcp.planning._up import plan_reader

    problem = parse_pddl(BW_DOMAIN, BW_PROBLEM)
    shared = plan_reader(problem.environment)
    built = []
    monkeypatch.setattr(PDDLReader, "__init__", lambda self, *a, **k: built.append(1))  # a new reader: recorded
    with make_engine(problem, "fast-downward") as engine:
        res = engine.solve(problem, timeout=30)
    assert res.status.name == "SOLVED_SATISFICING" and built == []
    assert plan_reader(problem.environment) is shared
    text = "\n".join(f"({a.action.name} {' '.join(str(p) for p in a.actual_parameters)})" for a in res.plan.actions)
    assert shared.parse_plan_string(problem, text) == res.plan


def test_docs_planning_lists_the_table():
    text = (PACKAGE.parent / "docs" / "PLANNING.md").read_text(encoding="utf-8")
    section = text[text.index("## The planner table"):text.index("## Planner choice")]
    rows = [line.split("|")[1].strip().strip("`") for line in section.splitlines() if line.startswith("| `")][1:]
    assert rows == list(planners.NAMES)
