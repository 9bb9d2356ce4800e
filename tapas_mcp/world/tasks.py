"""Reference tasks of the worlds as plain data (no pybullet import): goals and skill sequences."""

from __future__ import annotations

__all__ = ["PAPER_TASK_PLAN", "PAPER_TASK_GOAL", "SIZE_TOWER_GOAL", "COLOUR_TOWER_GOAL"]

#: kitchen, scenario "default": the paper's task (pie on the kitchen table; salmon heated and on the table)
PAPER_TASK_GOAL = ["(on pie table)", "(on salmon table)", "(heated salmon)"]

#: a skill sequence that reaches PAPER_TASK_GOAL (and leaves the fridge closed)
PAPER_TASK_PLAN: list[tuple[str, list]] = [
    ("walk_to", ["fridge"]), ("open", ["fridge"]), ("grab", ["pie"]), ("walk_to", ["table"]),
    ("put_on", ["pie", "table"]), ("walk_to", ["fridge"]), ("grab", ["salmon"]), ("close", ["fridge"]),
    ("walk_to", ["microwave"]), ("open", ["microwave"]), ("put_in", ["salmon", "microwave"]),
    ("close", ["microwave"]), ("switch_on", ["microwave"]), ("wait", [5]), ("switch_off", ["microwave"]),
    ("open", ["microwave"]), ("grab", ["salmon"]), ("walk_to", ["table"]), ("put_on", ["salmon", "table"]),
]

#: tabletop, scenario "sizes": largest at the bottom
SIZE_TOWER_GOAL = ["(on green blue)", "(on red green)", "(on-table blue)"]

#: tabletop, scenario "colours"
COLOUR_TOWER_GOAL = ["(on blue yellow)", "(on green blue)", "(on red green)", "(on-table yellow)"]
