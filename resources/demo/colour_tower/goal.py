# "Largest block at the bottom, the red block in the middle, the green block on top."
# The goal is computed from the model's own initial state, not hard-coded.
blocks = list(problem.objects(Block))


def size_of(x):
    return problem.initial_value(size(x)).constant_value()


def block_of(colour):
    return next(x for x in blocks if problem.initial_value(has_colour(x, colour)).bool_constant_value())


largest = max(blocks, key=size_of)
middle = block_of(red)
top = block_of(green)
problem.add_goal(on_table(largest))
problem.add_goal(on(middle, largest))
problem.add_goal(on(top, middle))
