# Goal part: conditions that must hold at the end of the plan.
# Runs after the domain and initial_state parts, in the same namespace.
problem.add_goal(package_at(letter, office))
problem.add_goal(package_at(parcel, depot))
problem.add_goal(robot_at(rob, depot))
