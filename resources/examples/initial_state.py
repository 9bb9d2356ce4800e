# Initial state part: objects and the initial values that differ from the defaults.
# Runs after the domain part, in the same namespace (uses Location, robot_at, problem, ...).

# Objects
depot = Object("depot", Location)
hall = Object("hall", Location)
office = Object("office", Location)
rob = Object("rob", Robot)
letter = Object("letter", Package)
parcel = Object("parcel", Package)
problem.add_objects([depot, hall, office, rob, letter, parcel])

# A corridor: depot <-> hall <-> office (connections in both directions)
for a, b in [(depot, hall), (hall, office)]:
    problem.set_initial_value(connected(a, b), True)
    problem.set_initial_value(connected(b, a), True)

problem.set_initial_value(robot_at(rob, depot), True)
problem.set_initial_value(hand_free(rob), True)
problem.set_initial_value(package_at(letter, depot), True)
problem.set_initial_value(package_at(parcel, hall), True)
