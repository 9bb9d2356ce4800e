# Blocksworld with colours and sizes (the TAPAS paper's Figure 1 task).
# Written in client-authored mode: this is what an MCP client sends to generate_domain.
from unified_planning.shortcuts import *

Block = UserType("Block")
Colour = UserType("Colour")

on = Fluent("on", BoolType(), x=Block, y=Block)
on_table = Fluent("on_table", BoolType(), x=Block)
clear = Fluent("clear", BoolType(), x=Block)
holding = Fluent("holding", BoolType(), x=Block)
hand_empty = Fluent("hand_empty", BoolType())
has_colour = Fluent("has_colour", BoolType(), x=Block, c=Colour)
size = Fluent("size", IntType(0, 100), x=Block)

pick_up = InstantaneousAction("pick_up", b=Block)
b = pick_up.parameter("b")
pick_up.add_precondition(clear(b))
pick_up.add_precondition(on_table(b))
pick_up.add_precondition(hand_empty())
pick_up.add_effect(holding(b), True)
pick_up.add_effect(on_table(b), False)
pick_up.add_effect(clear(b), False)
pick_up.add_effect(hand_empty(), False)

put_down = InstantaneousAction("put_down", b=Block)
b = put_down.parameter("b")
put_down.add_precondition(holding(b))
put_down.add_effect(on_table(b), True)
put_down.add_effect(clear(b), True)
put_down.add_effect(hand_empty(), True)
put_down.add_effect(holding(b), False)

# A block can be stacked only on a larger block (numeric precondition).
stack = InstantaneousAction("stack", b=Block, under=Block)
b = stack.parameter("b")
under = stack.parameter("under")
stack.add_precondition(holding(b))
stack.add_precondition(clear(under))
stack.add_precondition(LT(size(b), size(under)))
stack.add_effect(on(b, under), True)
stack.add_effect(clear(b), True)
stack.add_effect(hand_empty(), True)
stack.add_effect(holding(b), False)
stack.add_effect(clear(under), False)

unstack = InstantaneousAction("unstack", b=Block, under=Block)
b = unstack.parameter("b")
under = unstack.parameter("under")
unstack.add_precondition(on(b, under))
unstack.add_precondition(clear(b))
unstack.add_precondition(hand_empty())
unstack.add_effect(holding(b), True)
unstack.add_effect(clear(under), True)
unstack.add_effect(on(b, under), False)
unstack.add_effect(clear(b), False)
unstack.add_effect(hand_empty(), False)

problem = Problem("colour_size_tower")
for f in (on, on_table, clear, holding, has_colour):
    problem.add_fluent(f, default_initial_value=False)
problem.add_fluent(hand_empty, default_initial_value=True)
problem.add_fluent(size, default_initial_value=0)
for a in (pick_up, put_down, stack, unstack):
    problem.add_action(a)
