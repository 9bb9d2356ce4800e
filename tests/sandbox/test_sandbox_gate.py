"""The AST gate: legitimate UP code passes; every SECURITY.md payload class gets a readable issue."""

from __future__ import annotations

import pytest

from tapas_mcp.planning.sandbox import check_code

BLOCKSWORLD = '''
from unified_planning.shortcuts import *
import math
from fractions import Fraction

Block = UserType("Block")
on = Fluent("on", BoolType(), x=Block, y=Block)
ontable = Fluent("ontable", BoolType(), x=Block)
clear = Fluent("clear", BoolType(), x=Block)
holding = Fluent("holding", BoolType(), x=Block)
handempty = Fluent("handempty", BoolType())

pickup = InstantaneousAction("pickup", x=Block)
x = pickup.parameter("x")
pickup.add_precondition(And(clear(x), ontable(x), handempty()))
pickup.add_effect(holding(x), True)
pickup.add_effect(ontable(x), False)
pickup.add_effect(clear(x), False)
pickup.add_effect(handempty(), False)

stack = InstantaneousAction("stack", x=Block, y=Block)
x, y = stack.parameter("x"), stack.parameter("y")
stack.add_precondition(holding(x))
stack.add_precondition(clear(y))
stack.add_effect(on(x, y), True)
stack.add_effect(clear(y), False)

problem = Problem("blocksworld")
for f in [on, ontable, clear, holding, handempty]:
    problem.add_fluent(f, default_initial_value=False)
problem.add_action(pickup)
problem.add_action(stack)
blocks = [Object(f"b{i}", Block) for i in range(3)]
problem.add_objects(blocks)
names = {b.name: b for b in blocks}
def put_on_table(b):
    problem.set_initial_value(ontable(b), True)
    problem.set_initial_value(clear(b), True)
for b in blocks:
    put_on_table(b)
problem.set_initial_value(handempty(), True)
problem.add_goal(on(blocks[0], blocks[1]))
total = sum(len(str(b)) for b in blocks) + math.floor(Fraction(3, 2))
try:
    assert total > 0, "never"
except AssertionError as exc:
    raise ValueError(str(exc))
label = f"{len(blocks)} blocks"
kinds = type(problem)
lst = [1, 2]
lst.remove(1)
'''


def kinds(code: str) -> list[str]:
    return [i.message for i in check_code(code, "domain")]


def test_blocksworld_passes():
    assert check_code(BLOCKSWORLD, "domain") == []


@pytest.mark.parametrize(
    "code, needle",
    [
        ('import os; os.system("touch /tmp/owned")', "importing 'os'"),
        ("().__class__.__base__.__subclasses__()", "underscore"),
        ('getattr(__import__("os"), "sys" + "tem")("id")', "getattr"),
        ('import unified_planning as up; up.subprocess.getoutput("id")', "subprocess"),
        ('open("/etc/passwd").read()', "open"),
        ('import socket; socket.create_connection(("127.0.0.1", 22))', "importing 'socket'"),
        ("import subprocess", "importing 'subprocess'"),
        ("from os import system", "importing 'os'"),
        ("import ctypes", "importing 'ctypes'"),
        ("import pickle", "importing 'pickle'"),
        ("import unified_planning.engines.factory", "factory"),
        ("from unified_planning.shortcuts import get_environment", "get_environment"),
        ("x = get_environment().factory", "factory"),
        ("problem.environment.factory", "environment"),
        ('"{0.__class__}".format(1)', "format"),
        ('"{x.y}".format_map({})', "format_map"),
        ("@dec\ndef f():\n    pass", "decorators"),
        ("f = lambda x=__builtins__: x", "Lambda"),
        ("def g():\n    yield 1\nx = g().gi_frame.f_back.f_globals", "gi_frame"),
        ("try:\n    1/0\nexcept Exception as e:\n    e.tb_frame", "tb_frame"),
        ('T = type("T", (), {})', "type()"),
        ("t = type", "'type' may only"),
        ("class M(type):\n    pass", "ClassDef"),
        ("breakpoint()", "breakpoint"),
        ("input()", "input"),
        ('eval("1")', "eval"),
        ('exec("1")', "exec"),
        ("x = vars()", "vars"),
        ("x = globals()", "globals"),
        ("import time; time.sleep(600)", "importing 'time'"),
        ("ｅｖａｌ('1')", "non-ASCII"),
        ("x = ().__ｃｌａｓｓ__", "non-ASCII"),
        ("with open('x') as f:\n    pass", "With"),
        ("from . import x", "relative"),
        ("import importlib", "importing 'importlib'"),
        ("x = up.sys.modules", "sys"),
        ("import typing\ndef f(x: 'bad'):\n    pass\ntyping.get_type_hints(f)", "get_type_hints"),
        ("from typing import ForwardRef", "ForwardRef"),
    ],
)
def test_payloads_rejected(code, needle):
    issues = check_code(code, "domain")
    assert issues, code
    assert all(i.kind in ("forbidden", "limit", "syntax") and i.part == "domain" for i in issues)
    assert all(i.hint for i in issues)
    assert any(needle in i.message for i in issues), [i.message for i in issues]


def test_issue_fields_are_llm_readable():
    code = "from unified_planning.shortcuts import *\nx = 1\nimport os\n"
    (issue,) = [i for i in check_code(code, "initial_state") if "os" in i.message and "import" in i.message]
    assert issue.line == 3 and issue.source_line == "import os" and issue.part == "initial_state"
    assert "unified_planning" in issue.hint


def test_syntax_error():
    (issue,) = check_code("x = (1,\n", "goal")
    assert issue.kind == "syntax" and issue.line == 1 and issue.part == "goal"


def test_size_cap():
    (issue,) = check_code("x = 1\n" * 100, "domain", max_bytes=100)
    assert issue.kind == "limit" and "100 bytes" in issue.message


def test_nul_and_deep_nesting():
    assert check_code("x = 1\x00", "domain")[0].kind == "syntax"
    assert check_code("x = " + "(" * 500 + "1" + ")" * 500, "domain")  # too deep for the parser or walker


def test_many_issues_are_capped():
    assert len(check_code("import os\n" * 100, "domain")) <= 20
