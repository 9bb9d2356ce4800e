"""tapas_mcp.planning.model: exec of UP code parts, structural checks, summaries, PDDL export.

Runs in-process (no sandbox): model.py is pure and the sandbox calls it inside a hardened child.
"""

from __future__ import annotations

import builtins
import time
from pathlib import Path

import pytest

from fixtures.up_code import (
    BATTERY_DOMAIN,
    BATTERY_GOAL,
    BATTERY_INIT,
    BLOCKSWORLD_DOMAIN,
    BLOCKSWORLD_GOAL,
    BLOCKSWORLD_INIT,
    BROKEN_EQUALS_GOAL,
    BROKEN_GOAL_SATISFIED,
    BROKEN_GOAL_UNDECLARED_OBJECT,
    BROKEN_NO_PROBLEM_DOMAIN,
    BROKEN_RUNTIME_DOMAIN,
    BROKEN_SYNTAX_GOAL,
    BROKEN_UNDECLARED_FLUENT_DOMAIN,
    BROKEN_UNSET_NUMERIC_INIT,
    BROKEN_WRONG_ARITY_INIT,
    COLOUR_SIZE_DOMAIN,
    COLOUR_SIZE_GOAL,
    COLOUR_SIZE_INIT,
    SCENARIOS,
    marked_line,
    parts,
)
from tapas_mcp.planning.model import exec_parts
from tapas_mcp.planning.model.checks import check_problem
from tapas_mcp.planning.model.common import WARNING_PREFIX, blocking_issues, is_warning, type_str
from tapas_mcp.planning.model.summary import MAX_LISTED, summarize, to_pddl
from tapas_mcp.results import STAGES, CodePart, ModelBuild

EXAMPLES = Path(__file__).resolve().parents[2] / "resources" / "examples"
BW = (BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)


def build(domain, init=None, goal=None, stage="goal", ns=None) -> ModelBuild:
    return exec_parts(parts(domain, init, goal), stage, namespace=ns)


def build_ns(domain, init=None, goal=None, stage="goal"):
    ns = {"__builtins__": builtins}
    return build(domain, init, goal, stage, ns), ns


def only_blocking(b: ModelBuild):
    return blocking_issues(b.issues)


def find(b: ModelBuild, text: str):
    hits = [i for i in b.issues if text in i.message]
    assert hits, f"no issue containing {text!r} in {[i.message for i in b.issues]}"
    return hits[0]


# --------------------------------------------------------------------------------------------
# good fixtures
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_fixtures_build_ok_at_every_stage(name, stage):
    t0 = time.perf_counter()
    b = build(*SCENARIOS[name], stage=stage)
    took = time.perf_counter() - t0
    assert b.ok, b.issues
    assert b.stage == stage
    if stage != "domain":
        assert b.issues == []  # no warnings either
    assert b.summary is not None and b.domain_pddl and b.problem_pddl
    assert "(define (domain" in b.domain_pddl and "(define (problem" in b.problem_pddl
    assert 0 < b.elapsed_s <= took + 1e-4  # the build's own time, measured around the code it ran
    assert ModelBuild.model_validate(b.model_dump(mode="json")) == b


def test_blocksworld_summary():
    s = build(*BW).summary
    assert s.name == "blocksworld"
    assert [(t.name, t.parent) for t in s.types] == [("Block", None)]
    fl = {f.name: f for f in s.fluents}
    assert set(fl) == {"on", "ontable", "clear", "holding", "handempty"}
    assert all(f.type == "bool" and f.default == "false" for f in fl.values())
    assert [(p.name, p.type) for p in fl["on"].params] == [("x", "Block"), ("y", "Block")]
    acts = {a.name: a for a in s.actions}
    assert set(acts) == {"pickup", "putdown", "stack", "unstack"}
    assert "holding(x)" in acts["stack"].preconditions
    assert "on(x, y) := true" in acts["stack"].effects
    assert [(o.name, o.type) for o in s.objects] == [("b1", "Block"), ("b2", "Block"), ("b3", "Block")]
    assert "on(b2, b1) := true" in s.initial_values and len(s.initial_values) == 6
    assert s.goals == ["on(b2, b3)"]
    assert s.numeric is False
    assert "NEGATIVE_CONDITIONS" in s.features and "INT_FLUENTS" not in s.features


def test_colour_size_summary_is_numeric():
    b = build(COLOUR_SIZE_DOMAIN, COLOUR_SIZE_INIT, COLOUR_SIZE_GOAL)
    s = b.summary
    fl = {f.name: f for f in s.fluents}
    assert fl["size"].type == "int" and fl["size"].default is None
    assert fl["has_colour"].type == "bool"
    assert [p.type for p in fl["has_colour"].params] == ["Block", "Colour"]
    stack = next(a for a in s.actions if a.name == "stack")
    assert "(size(x) < size(y))" in stack.preconditions
    assert s.numeric is True and "INT_FLUENTS" in s.features
    assert "size(b1) := 3" in s.initial_values
    assert s.goals == ["ontable(b1)", "on(b2, b1)", "on(b3, b2)"]
    assert "(:functions" in b.domain_pddl and "(size ?b - block)" in b.domain_pddl
    assert "(= (size b1) 3)" in b.problem_pddl


def test_battery_summary_is_numeric():
    b = build(BATTERY_DOMAIN, BATTERY_INIT, BATTERY_GOAL)
    s = b.summary
    fl = {f.name: f for f in s.fluents}
    assert fl["battery"].type == "int[0,100]"
    move = next(a for a in s.actions if a.name == "move")
    assert "battery(r) -= 5" in move.effects
    assert "(5 <= battery(r))" in move.preconditions
    assert "(20 <= battery(robot1))" in s.goals
    assert s.numeric is True
    assert {"INT_FLUENTS", "DECREASE_EFFECTS", "BOUNDED_TYPES"} <= set(s.features)
    assert "(= (battery robot1) 40)" in b.problem_pddl


def test_domain_stage_has_no_objects_and_ignores_later_parts():
    # parts beyond the stage are ignored, even broken ones
    b = exec_parts(parts(BLOCKSWORLD_DOMAIN, "this is not python", "nor this"), "domain")
    assert b.ok and b.issues == []
    assert b.summary.objects == [] and b.summary.goals == []
    b = exec_parts(parts(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, "this is not python"), "initial_state")
    assert b.ok and len(b.summary.objects) == 3 and b.summary.goals == []


def test_examples_build_ok_and_readme():
    codes = [(EXAMPLES / f).read_text() for f in ("domain.py", "initial_state.py", "goal.py")]
    b = build(*codes)
    assert b.ok and b.issues == []
    s = b.summary
    assert s.name == "robot_delivery" and len(s.actions) == 3 and len(s.goals) == 3
    assert not s.numeric
    assert "generic" in (EXAMPLES / "README.md").read_text().lower()
    for stage in STAGES:
        assert exec_parts(parts(*codes), stage).ok


def test_credits_stream_off_and_prints_allowed(capsys):
    from unified_planning.shortcuts import get_environment

    get_environment().credits_stream = __import__("sys").stdout
    b = build(BLOCKSWORLD_DOMAIN + "\nprint('hello from domain')\n", BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)
    assert b.ok
    assert get_environment().credits_stream is None


def test_codepart_dicts_accepted():
    b = exec_parts([{"stage": "domain", "code": BLOCKSWORLD_DOMAIN}], "domain")  # type: ignore[list-item]
    assert b.ok


# --------------------------------------------------------------------------------------------
# broken variants: right part, kind and line
# --------------------------------------------------------------------------------------------

def test_broken_runtime_domain():
    b = build(BROKEN_RUNTIME_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)
    assert not b.ok and len(b.issues) == 1
    i = b.issues[0]
    assert (i.part, i.kind, i.exception_type) == ("domain", "runtime", "UPTypeError")
    assert i.line == marked_line(BROKEN_RUNTIME_DOMAIN)
    assert i.source_line.startswith("pickup.add_effect(holding(x), 1)")
    assert "True/False" in i.hint
    assert b.summary is None and b.domain_pddl is None  # no `problem` yet


def test_broken_wrong_arity_init():
    b = build(BLOCKSWORLD_DOMAIN, BROKEN_WRONG_ARITY_INIT, BLOCKSWORLD_GOAL)
    assert not b.ok
    (i,) = only_blocking(b)
    assert (i.part, i.kind, i.exception_type) == ("initial_state", "runtime", "UPExpressionDefinitionError")
    assert i.line == marked_line(BROKEN_WRONG_ARITY_INIT)
    assert "arity" in i.message and "as many" in i.hint
    # the partial problem is still summarised (domain + first init lines)
    assert b.summary is not None and len(b.summary.actions) == 4
    assert b.domain_pddl is None


def test_broken_undeclared_fluent():
    b = build(BROKEN_UNDECLARED_FLUENT_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)
    assert not b.ok
    (i,) = only_blocking(b)  # one issue per fluent, listing where it is used
    assert (i.part, i.kind) == ("domain", "structure")
    assert "'holding'" in i.message and "action 'pickup'" in i.message
    assert "problem.add_fluent(holding" in i.hint
    # also at the domain stage
    b = build(BROKEN_UNDECLARED_FLUENT_DOMAIN, stage="domain")
    assert not b.ok and only_blocking(b)[0].part == "domain"


def test_broken_goal_undeclared_object():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BROKEN_GOAL_UNDECLARED_OBJECT)
    assert not b.ok
    (i,) = only_blocking(b)
    assert (i.part, i.kind) == ("initial_state", "structure")
    assert "'b9'" in i.message and "goal 'on(b2, b9)'" in i.message
    assert "problem.add_object(Object('b9', Block))" in i.hint


def test_broken_no_problem():
    b = build(BROKEN_NO_PROBLEM_DOMAIN, stage="domain")
    assert not b.ok
    (i,) = b.issues
    assert (i.part, i.kind) == ("domain", "output") and "`problem`" in i.message
    # later parts then fail on the name: reported where it happens, hint points at the domain
    b = build(BROKEN_NO_PROBLEM_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL)
    (i,) = b.issues
    assert (i.part, i.kind, i.exception_type) == ("initial_state", "runtime", "NameError")
    assert i.line == 4 and "domain part must create" in i.hint


def test_broken_equals_goal():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BROKEN_EQUALS_GOAL)
    assert not b.ok
    lint = find(b, "Python `==`")
    assert (lint.part, lint.kind, lint.line) == ("goal", "structure", marked_line(BROKEN_EQUALS_GOAL))
    assert "Equals(" in lint.hint
    const = find(b, "constant false")
    assert const.part == "goal"
    assert not any("PDDL" in i.message for i in b.issues)  # consequence, not reported twice


def test_broken_syntax_goal():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BROKEN_SYNTAX_GOAL)
    assert not b.ok
    (i,) = b.issues
    assert (i.part, i.kind, i.line) == ("goal", "syntax", marked_line(BROKEN_SYNTAX_GOAL))


def test_broken_unset_numeric_init():
    b = build(BATTERY_DOMAIN, BROKEN_UNSET_NUMERIC_INIT, BATTERY_GOAL)
    assert not b.ok
    (i,) = only_blocking(b)
    assert (i.part, i.kind) == ("initial_state", "structure")
    assert "numeric fluent 'battery'" in i.message and "default_initial_value" in i.hint


def test_goal_already_satisfied_is_a_warning():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BROKEN_GOAL_SATISFIED)
    assert b.ok
    (i,) = b.issues
    assert is_warning(i) and i.message.startswith(WARNING_PREFIX) and i.part == "goal"
    assert "already hold" in i.message


# --------------------------------------------------------------------------------------------
# runtime hints and traceback mapping
# --------------------------------------------------------------------------------------------

def test_missing_shortcuts_import_hint():
    code = BLOCKSWORLD_DOMAIN.replace("from unified_planning.shortcuts import *\n", "")
    b = build(code, stage="domain")
    (i,) = b.issues
    assert i.exception_type == "NameError" and i.line == 2  # Block = UserType(...)
    assert "from unified_planning.shortcuts import *" in i.hint


def test_name_error_suggests_close_names():
    b = build(*BW[:2], "problem.add_goal(on(b2, b33))\n")
    (i,) = b.issues
    assert i.part == "goal" and i.line == 1 and "b3" in i.hint


def test_attribute_error_suggests_method():
    b = build(*BW[:2], "\n\nproblem.add_goall(on(b2, b3))\n")
    (i,) = b.issues
    assert (i.part, i.line, i.exception_type) == ("goal", 3, "AttributeError")
    assert "add_goal" in i.hint


def test_set_initial_value_on_non_fluent_hint():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT + "problem.set_initial_value(b1, True)\n", BLOCKSWORLD_GOAL)
    (i,) = b.issues
    assert i.part == "initial_state" and i.line == len(BLOCKSWORLD_INIT.splitlines()) + 1
    assert "fluent expression" in i.hint


def test_bad_initial_value_type_hint():
    init = BLOCKSWORLD_INIT.replace("problem.set_initial_value(handempty, True)", "problem.set_initial_value(handempty, 1)")
    b = build(BLOCKSWORLD_DOMAIN, init, BLOCKSWORLD_GOAL)
    (i,) = b.issues
    assert i.exception_type == "UPTypeError" and "bool fluents take True/False" in i.hint


def test_string_type_hint():
    b = build("from unified_planning.shortcuts import *\nf = Fluent('f', BoolType(), x='Block')\n", stage="domain")
    (i,) = b.issues
    assert i.line == 2 and "UserType" in i.hint


def test_error_inside_helper_from_another_part():
    domain = BLOCKSWORLD_DOMAIN + "\ndef stack_goal(a, b):\n    return on(a)\n"
    b = build(domain, BLOCKSWORLD_INIT, "x = 1\nproblem.add_goal(stack_goal(b2, b3))\n")
    (i,) = b.issues
    assert (i.part, i.line) == ("goal", 2)
    assert "domain part" in i.message


def test_system_exit_is_an_issue():
    b = build("raise SystemExit(3)\n", stage="domain")
    (i,) = b.issues
    assert (i.kind, i.exception_type, i.line) == ("runtime", "SystemExit", 1)


def test_duplicate_name_hint():
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT + "problem.add_object(b1)\n", BLOCKSWORLD_GOAL)
    (i,) = b.issues
    assert i.exception_type == "UPProblemDefinitionError" and "distinct name" in i.hint


# --------------------------------------------------------------------------------------------
# parts handling and `problem` checks
# --------------------------------------------------------------------------------------------

def test_missing_and_duplicate_parts():
    b = exec_parts([CodePart(stage="domain", code=BLOCKSWORLD_DOMAIN)], "goal")
    assert not b.ok and {i.part for i in b.issues} == {"initial_state", "goal"}
    assert all(i.kind == "structure" and "missing" in i.message for i in b.issues)
    b = exec_parts(parts(BLOCKSWORLD_DOMAIN) * 2, "domain")
    assert not b.ok and "more than once" in b.issues[0].message


def test_problem_not_a_problem():
    b = build(BLOCKSWORLD_DOMAIN, "problem = 'oops'\n", stage="initial_state")
    (i,) = b.issues
    assert (i.part, i.kind) == ("initial_state", "output") and "str" in i.message


def test_rebinding_problem_in_later_part_warns():
    init = 'problem = Problem("again")\n' + BLOCKSWORLD_INIT
    b = build(BLOCKSWORLD_DOMAIN, init, BLOCKSWORLD_GOAL)
    w = find(b, "created a new Problem")
    assert is_warning(w) and w.part == "initial_state"
    assert not b.ok  # and the new problem has no actions/fluents
    assert {i.part for i in only_blocking(b)} == {"domain"}


def test_lint_python_boolean_operators():
    domain = BLOCKSWORLD_DOMAIN.replace(
        "pickup.add_precondition(ontable(x))\n", "pickup.add_precondition(ontable(x) and clear(x))\n"
    ).replace("putdown.add_precondition(holding(x))\n", "putdown.add_precondition(not holding(x))\n")
    b = build(domain, stage="domain")
    assert not b.ok
    a = find(b, "Python `and`")
    assert a.line == domain.splitlines().index("pickup.add_precondition(ontable(x) and clear(x))") + 1
    assert "And(" in a.hint
    assert find(b, "Python `not`").hint.startswith("use Not(")
    # plain Python boolean logic outside UP calls is fine
    ok = build(BLOCKSWORLD_DOMAIN + "\nif True and not False:\n    pass\n", stage="domain")
    assert ok.ok and ok.issues == []


# --------------------------------------------------------------------------------------------
# structural checks on hand-built problems
# --------------------------------------------------------------------------------------------

HEAD = "from unified_planning.shortcuts import *\n"


def test_domain_without_actions_or_fluents():
    b = build(HEAD + "problem = Problem('empty')\n", stage="domain")
    msgs = [i.message for i in b.issues]
    assert not b.ok and "the problem has no fluents" in msgs and "the problem has no actions" in msgs
    assert {i.part for i in b.issues} == {"domain"}


def test_objects_in_domain_warns():
    b = build(BLOCKSWORLD_DOMAIN + "problem.add_object(Object('b1', Block))\n", stage="domain")
    assert b.ok
    w = find(b, "objects normally belong")
    assert is_warning(w) and w.part == "domain"


def test_initial_state_needs_objects_and_goal_stage_needs_goals():
    b = build(BLOCKSWORLD_DOMAIN, "# nothing\n", stage="initial_state")
    assert not b.ok and find(b, "no objects").part == "initial_state"
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, "# no goal\n")
    assert not b.ok and find(b, "no goals").part == "goal"


def test_undeclared_fluent_in_initial_state_and_goal():
    init = BLOCKSWORLD_INIT + "heavy = Fluent('heavy', BoolType(), x=Block)\nproblem.set_initial_value(heavy(b1), True)\n"
    b = build(BLOCKSWORLD_DOMAIN, init, "problem.add_goal(heavy(b2))\n")
    (i,) = only_blocking(b)
    assert i.part == "domain" and "'heavy'" in i.message
    assert "initial value 'heavy(b1) := true'" in i.message and "goal 'heavy(b2)'" in i.message


def test_undeclared_object_in_initial_state():
    init = BLOCKSWORLD_INIT + "b4 = Object('b4', Block)\nproblem.set_initial_value(clear(b4), True)\n"
    b = build(BLOCKSWORLD_DOMAIN, init, BLOCKSWORLD_GOAL)
    (i,) = only_blocking(b)
    assert i.part == "initial_state" and "'b4'" in i.message


def test_constant_precondition_from_python_eq_in_variable():
    # the lint cannot see this one (== outside the call); the structural check still does
    domain = BLOCKSWORLD_DOMAIN.replace(
        "stack.add_precondition(Not(Equals(x, y)))\n", "same = (x == y)\nstack.add_precondition(same)\n"
    )
    b = build(domain, stage="domain")
    assert not b.ok
    i = find(b, "constant false")
    assert i.part == "domain" and "Equals" in i.hint


def test_numeric_parameter_is_not_pddl():
    code = HEAD + (
        "f = Fluent('f', BoolType())\n"
        "a = InstantaneousAction('a', n=IntType(0, 3))\n"
        "a.add_effect(f, True)\n"
        "problem = Problem('p')\nproblem.add_fluent(f, default_initial_value=False)\nproblem.add_action(a)\n"
    )
    b = build(code, stage="domain")
    assert not b.ok
    assert find(b, "PDDL allows only object").part == "domain"


def test_name_clash_in_pddl_warns():
    code = BLOCKSWORLD_DOMAIN.replace(
        'handempty = Fluent("handempty", BoolType())\n',
        'handempty = Fluent("handempty", BoolType())\nblock = Fluent("block", BoolType())\n',
    ).replace("problem.add_actions(", "problem.add_fluent(block, default_initial_value=False)\nproblem.add_actions(")
    b = build(code, stage="domain")
    assert b.ok
    w = find(b, "same name in PDDL")
    assert is_warning(w)


def test_symbolic_fluent_without_default_warns_and_empty_type_warns():
    code = HEAD + (
        "Block = UserType('Block')\nArm = UserType('Arm')\n"
        "clear = Fluent('clear', BoolType(), x=Block)\n"
        "grab = InstantaneousAction('grab', a=Arm, x=Block)\n"
        "grab.add_precondition(clear(grab.parameter('x')))\n"
        "grab.add_effect(clear(grab.parameter('x')), False)\n"
        "problem = Problem('p')\nproblem.add_fluent(clear)\nproblem.add_action(grab)\n"
    )
    init = "b1 = Object('b1', Block)\nb2 = Object('b2', Block)\nproblem.add_objects([b1, b2])\nproblem.set_initial_value(clear(b1), True)\n"
    b = build(code, init, "problem.add_goal(Not(clear(b1)))\n")
    assert b.ok
    assert is_warning(find(b, "the fluent 'clear' has no default and 1 of its 2"))
    assert is_warning(find(b, "no objects of type 'Arm'"))


def test_check_problem_direct():
    from unified_planning.shortcuts import BoolType, Fluent, InstantaneousAction, Object, Problem, UserType

    Thing = UserType("Thing")
    seen = Fluent("seen", BoolType(), t=Thing)
    hidden = Fluent("hidden_f", BoolType(), t=Thing)
    look = InstantaneousAction("look", t=Thing)
    look.add_precondition(hidden(look.parameter("t")))
    look.add_effect(seen(look.parameter("t")), True)
    p = Problem("direct")
    p.add_fluent(seen, default_initial_value=False)
    p.add_action(look)
    t1 = Object("t1", Thing)
    p.add_object(t1)
    p.add_goal(seen(t1))
    issues = check_problem(p, "goal")
    assert [i.part for i in blocking_issues(issues)] == ["domain"]
    assert "'hidden_f'" in issues[0].message
    assert blocking_issues(check_problem(p, "domain"))[0].message == issues[0].message
    with pytest.raises(ValueError):
        check_problem(p, "nope")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# summarize / to_pddl / type_str
# --------------------------------------------------------------------------------------------

def test_summary_caps_initial_values():
    init = (
        "blocks = [Object(f'b{i}', Block) for i in range(250)]\nproblem.add_objects(blocks)\n"
        "for b in blocks:\n    problem.set_initial_value(clear(b), True)\n"
    )
    b = build(BLOCKSWORLD_DOMAIN, init, stage="initial_state")
    assert b.ok
    iv = b.summary.initial_values
    assert len(iv) == MAX_LISTED + 1 and iv[-1] == f"... {250 - MAX_LISTED} more"


def test_to_pddl_does_not_touch_the_problem():
    b, ns = build_ns(*BW)
    p = ns["problem"]
    before = dict(p.explicit_initial_values)
    d, pr = to_pddl(p)
    assert dict(p.explicit_initial_values) == before
    assert "(:action stack" in d and "(on b2 b3)" in pr
    # summarize twice gives the same answer (no hidden mutation)
    assert summarize(p) == summarize(p) == b.summary


def test_type_str():
    from unified_planning.shortcuts import BoolType, Fraction, IntType, RealType, UserType

    assert type_str(BoolType()) == "bool"
    assert type_str(IntType()) == "int"
    assert type_str(IntType(0, 100)) == "int[0,100]"
    assert type_str(IntType(0, None)) == "int[0,inf]"
    assert type_str(RealType()) == "real"
    assert type_str(RealType(0, Fraction(3, 2))) == "real[0,1.5]"
    assert type_str(UserType("Crate")) == "Crate"


def test_durative_action_summary():
    code = HEAD + (
        "f = Fluent('f', BoolType())\n"
        "d = DurativeAction('work')\nd.set_fixed_duration(5)\n"
        "d.add_condition(StartTiming(), Not(f))\nd.add_effect(EndTiming(), f, True)\n"
        "problem = Problem('temporal')\nproblem.add_fluent(f, default_initial_value=False)\nproblem.add_action(d)\n"
    )
    b = build(code, stage="domain")
    assert b.ok, b.issues
    (a,) = b.summary.actions
    assert a.preconditions[0].startswith("duration") and any("(not f)" in c for c in a.preconditions)
    assert any("f := true" in e for e in a.effects)
    assert "CONTINUOUS_TIME" in b.summary.features
    assert ":durative-actions" in b.domain_pddl


# --------------------------------------------------------------------------------------------
# sandbox readiness: after import, builds need no new imports and no file reads
# --------------------------------------------------------------------------------------------

_AUDIT_SCRIPT = r"""
import sys
sys.path[:0] = [sys.argv[1], sys.argv[2]]
import tapas_mcp.planning.model as m
from fixtures import up_code as u
bad = []
def hook(ev, args):
    if ev == "open" and not str(args[0]).startswith("<"):
        bad.append(("open", str(args[0])))
        raise PermissionError("blocked by test")
    if ev == "import" and args[0] not in sys.modules:
        bad.append(("import", args[0]))
sys.addaudithook(hook)
cases = list(u.SCENARIOS.values()) + [
    (u.BROKEN_RUNTIME_DOMAIN, u.BLOCKSWORLD_INIT, u.BLOCKSWORLD_GOAL),
    (u.BLOCKSWORLD_DOMAIN, u.BROKEN_WRONG_ARITY_INIT, u.BLOCKSWORLD_GOAL),
    (u.BLOCKSWORLD_DOMAIN, u.BLOCKSWORLD_INIT, u.BROKEN_EQUALS_GOAL),
    (u.BLOCKSWORLD_DOMAIN, u.BLOCKSWORLD_INIT, u.BROKEN_SYNTAX_GOAL),
    (u.BLOCKSWORLD_DOMAIN, u.BLOCKSWORLD_INIT, u.BROKEN_GOAL_SATISFIED),
    (u.BLOCKSWORLD_DOMAIN, u.BLOCKSWORLD_INIT, u.BROKEN_GOAL_UNDECLARED_OBJECT),
    (u.BATTERY_DOMAIN, u.BROKEN_UNSET_NUMERIC_INIT, u.BATTERY_GOAL),
    (u.BROKEN_UNDECLARED_FLUENT_DOMAIN, u.BLOCKSWORLD_INIT, u.BLOCKSWORLD_GOAL),
]
results = [m.job_build_model({"parts": [p.model_dump() for p in u.parts(*c)], "stage": "goal"})["ok"] for c in cases]
assert results == [True, True, True] + [False] * 4 + [True] + [False] * 3, results
print("BAD", bad)
"""


def test_builds_need_no_imports_or_file_reads_after_import(tmp_path):
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    script = tmp_path / "audit.py"
    script.write_text(_AUDIT_SCRIPT)
    out = subprocess.run([sys.executable, str(script), str(repo), str(repo / "tests")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "BAD []" in out.stdout, out.stdout


def test_job_build_model_payload_roundtrip():
    from tapas_mcp.planning.model import job_build_model

    raw = job_build_model({"parts": [p.model_dump(mode="json") for p in parts(*BW)], "stage": "goal"})
    b = ModelBuild.model_validate(raw)
    assert b.ok and b.summary.goals == ["on(b2, b3)"]


def test_float_on_int_fluent_hint():
    domain = BATTERY_DOMAIN.replace("move.add_decrease_effect(battery(r), 5)", "move.add_decrease_effect(battery(r), 2.5)")
    b = build(domain, stage="domain")
    (i,) = b.issues
    assert i.exception_type == "UPTypeError" and "RealType" in i.hint
    assert i.line == marked_line(domain, "2.5)")


def test_python_bool_attribute_hint():
    b = build(*BW[:2], "g = on(b2, b3) == on(b2, b3)\nproblem.add_goal(g.fluent())\n")
    (i,) = b.issues
    assert (i.part, i.line, i.exception_type) == ("goal", 2, "AttributeError")
    assert "Equals(a, b)" in i.hint


def test_lint_ignores_plain_python_tests_inside_calls():
    goal = (
        "blocks = [b1, b2, b3]\n"
        "problem.add_goal(And(*[clear(b) for b in blocks if b != b1 and b != b2]))\n"
        "problem.add_goal(on(b2, b3) if len(blocks) == 3 else on(b3, b2))\n"
    )
    b = build(*BW[:2], goal)
    assert b.ok and b.issues == [], b.issues


def test_metric_with_undeclared_fluent():
    goal = BLOCKSWORLD_GOAL + (
        "cost = Fluent('cost', IntType())\n"
        "problem.add_quality_metric(MinimizeExpressionOnFinalState(cost()))\n"
    )
    b = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, goal)
    assert not b.ok
    (i,) = only_blocking(b)
    assert i.part == "domain" and "'cost'" in i.message and "quality metric" in i.message
    # a well-formed metric is fine
    ok = build(BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT, BLOCKSWORLD_GOAL + "problem.add_quality_metric(MinimizeSequentialPlanLength())\n")
    assert ok.ok and "PLAN_LENGTH" in ok.summary.features


def test_an_exception_or_warning_text_from_the_code_is_capped():
    from tapas_mcp.planning.model.common import MAX_EXCEPTION_CHARS

    loud = BLOCKSWORLD_DOMAIN + "\nclass " + "E" * 500 + "(Exception): pass\nraise " + "E" * 500 + "('x' * 10_000)\n"
    issue = next(i for i in build(loud, stage="domain").issues if i.kind == "runtime")
    assert len(issue.exception_type) < 250 and issue.exception_type.endswith("[300 more characters cut]")
    assert issue.message.endswith(f"… [{10_000 - MAX_EXCEPTION_CHARS} more characters cut]")
    assert len(issue.message) < 2 * 250 + MAX_EXCEPTION_CHARS + 50
    warned = build(BLOCKSWORLD_DOMAIN + "\nimport warnings\nwarnings.warn('w' * 9_000)\n", stage="domain")
    w = next(i for i in warned.issues if i.exception_type == "UserWarning")
    assert is_warning(w) and w.message.endswith(f"… [{9_000 - MAX_EXCEPTION_CHARS} more characters cut]")
    short = next(i for i in build(BLOCKSWORLD_DOMAIN + "\nraise ValueError('short')\n", stage="domain").issues
                 if i.kind == "runtime")
    assert short.message == "ValueError: short"
