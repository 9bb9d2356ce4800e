# Domain part: types, fluents, actions and the `problem` object.
# Scenario: a robot delivers packages between connected locations; it carries one package at a time.
from unified_planning.shortcuts import *

# Types
Location = UserType("Location")
Robot = UserType("Robot")
Package = UserType("Package")

# Fluents (predicates): bool fluents with parameters typed by the user types above
robot_at = Fluent("robot_at", BoolType(), r=Robot, l=Location)
package_at = Fluent("package_at", BoolType(), p=Package, l=Location)
connected = Fluent("connected", BoolType(), a=Location, b=Location)
carrying = Fluent("carrying", BoolType(), r=Robot, p=Package)
hand_free = Fluent("hand_free", BoolType(), r=Robot)

# Actions: parameters, preconditions, effects
move = InstantaneousAction("move", r=Robot, frm=Location, to=Location)
r, frm, to = move.parameter("r"), move.parameter("frm"), move.parameter("to")
move.add_precondition(robot_at(r, frm))
move.add_precondition(connected(frm, to))
move.add_precondition(Not(Equals(frm, to)))
move.add_effect(robot_at(r, frm), False)
move.add_effect(robot_at(r, to), True)

pick_up = InstantaneousAction("pick_up", r=Robot, p=Package, l=Location)
r, p, l = pick_up.parameter("r"), pick_up.parameter("p"), pick_up.parameter("l")
pick_up.add_precondition(robot_at(r, l))
pick_up.add_precondition(package_at(p, l))
pick_up.add_precondition(hand_free(r))
pick_up.add_effect(package_at(p, l), False)
pick_up.add_effect(carrying(r, p), True)
pick_up.add_effect(hand_free(r), False)

drop = InstantaneousAction("drop", r=Robot, p=Package, l=Location)
r, p, l = drop.parameter("r"), drop.parameter("p"), drop.parameter("l")
drop.add_precondition(robot_at(r, l))
drop.add_precondition(carrying(r, p))
drop.add_effect(carrying(r, p), False)
drop.add_effect(package_at(p, l), True)
drop.add_effect(hand_free(r), True)

# The problem: add every fluent (with a default) and every action
problem = Problem("robot_delivery")
problem.add_fluent(robot_at, default_initial_value=False)
problem.add_fluent(package_at, default_initial_value=False)
problem.add_fluent(connected, default_initial_value=False)
problem.add_fluent(carrying, default_initial_value=False)
problem.add_fluent(hand_free, default_initial_value=False)
problem.add_action(move)
problem.add_action(pick_up)
problem.add_action(drop)
