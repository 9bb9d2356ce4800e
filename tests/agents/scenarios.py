"""UP code for the adaptation scenarios (what a scripted LLM 'writes'; built from tests/fixtures)."""

from __future__ import annotations

from tests.fixtures.up_code import BATTERY_DOMAIN, BATTERY_INIT, BLOCKSWORLD_DOMAIN, BLOCKSWORLD_INIT

__all__ = [
    "BW_NL", "BW_INIT_NL", "COLOUR_DOMAIN", "COLOUR_INIT", "SIZE_DOMAIN", "SIZE_INIT",
    "GRIPPERS_DOMAIN", "GRIPPERS_INIT_TEMPLATE", "BATTERY_DOMAIN", "BATTERY_INIT",
]

BW_NL = "Blocksworld: blocks on a table, one robot hand picks up, puts down, stacks and unstacks blocks."
BW_INIT_NL = "Three blocks b1, b2, b3: b2 is on b1; b1 and b3 are on the table; the hand is empty."

# Figure 1: the domain gains a colour fluent
COLOUR_DOMAIN = (
    BLOCKSWORLD_DOMAIN.replace('Block = UserType("Block")\n', 'Block = UserType("Block")\nColor = UserType("Color")\n')
    .replace('handempty = Fluent("handempty", BoolType())\n',
             'handempty = Fluent("handempty", BoolType())\ncolor = Fluent("color", BoolType(), b=Block, c=Color)\n')
    .replace("for f in (on, ontable, clear, holding, handempty):", "for f in (on, ontable, clear, holding, handempty, color):")
)
COLOUR_INIT = BLOCKSWORLD_INIT + """\
red = Object("red", Color)
green = Object("green", Color)
blue = Object("blue", Color)
problem.add_objects([red, green, blue])
problem.set_initial_value(color(b1, red), True)
problem.set_initial_value(color(b2, green), True)
problem.set_initial_value(color(b3, blue), True)
"""

# the paper's domain-diff figure: a numeric size fluent and a stack precondition
SIZE_DOMAIN = (
    BLOCKSWORLD_DOMAIN.replace('handempty = Fluent("handempty", BoolType())\n',
                               'handempty = Fluent("handempty", BoolType())\nsize = Fluent("size", IntType(), b=Block)\n')
    .replace("stack.add_precondition(Not(Equals(x, y)))\n",
             "stack.add_precondition(Not(Equals(x, y)))\nstack.add_precondition(LT(size(x), size(y)))\n")
    .replace("problem.add_actions([pickup, putdown, stack, unstack])\n",
             "problem.add_fluent(size)\nproblem.add_actions([pickup, putdown, stack, unstack])\n")
)
SIZE_INIT = BLOCKSWORLD_INIT + """\
problem.set_initial_value(size(b1), 3)
problem.set_initial_value(size(b2), 1)
problem.set_initial_value(size(b3), 2)
"""

# battery: grippers without battery first; the domain then gains the numeric fluent and effects
GRIPPERS_DOMAIN = (
    BATTERY_DOMAIN.replace('battery = Fluent("battery", IntType(0, 100), r=Robot)\n', "")
    .replace("move.add_precondition(GE(battery(r), 5))  # each move costs 5 battery units\n", "")
    .replace("move.add_decrease_effect(battery(r), 5)\n", "")
    .replace("problem.add_fluent(battery)  # no default: the initial state must give every robot its level\n", "")
)
GRIPPERS_INIT_TEMPLATE = BATTERY_INIT.replace("problem.set_initial_value(battery(robot), 40)\n", "")
