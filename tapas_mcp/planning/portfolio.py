"""The portfolio schedule as data: per problem kind, which configurations run, when each starts and
with which share of the budget (``timeout_s``).

``planner: "auto"`` (planning.api.solve_pddl) runs the schedule as a staggered race of sandboxed
jobs: the first slot starts at once with the whole budget; a later slot starts ``start_s`` seconds
after the solve began, when no earlier job has answered, with ``share`` of the budget left at that
moment. The first valid plan wins and the other jobs are killed; ``unsolvable`` is decisive only from
the first slot and only when proven (``SolveResult.proven``: a planner that gave up may be wrong). The parent process does not parse the problem, so it starts a later slot by its
position (``slot`` in the job's payload) and the job picks that slot's planner by the problem's kind
(``solver.schedule_kind``, :func:`slot_for`). A kind with fewer slots answers a later slot at once, without a
planner run (a non-decisive ``unsupported``).

Kinds: ``classical``; ``numeric-compiled`` (numeric, every numeric fluent a bounded integer:
Fast Downward runs on the bounded-integer compilation); ``numeric`` (any other numeric problem);
``temporal``.
"""

from __future__ import annotations

from dataclasses import dataclass

from tapas_mcp.planning import planners

__all__ = ["Slot", "SCHEDULE", "KINDS", "slot_for", "stagger_s", "second_planner", "describe_auto"]


@dataclass(frozen=True)
class Slot:
    planner: str  # "auto" (the first choice by kind: solver.choose_planner) or a planners.PLANNERS name
    start_s: float = 0.0  # seconds after the solve began
    share: float = 1.0  # fraction of the budget left at start_s
    why: str = ""  # said in planner_reason when this slot wins

    def __post_init__(self) -> None:
        if self.planner != "auto" and not planners.known(self.planner):
            raise ValueError(f"portfolio slot names {self.planner!r}, which is not in the planner table")


KINDS = ("classical", "numeric-compiled", "numeric", "temporal")

#: problem kind -> its slots, in start order (the first is always "auto" at 0 s)
SCHEDULE: dict[str, tuple[Slot, ...]] = {
    "classical": (
        Slot("auto"),
        Slot("fast-downward-hmax", 3.0, 1.0, "h^max-ordered eager search, robust on dead-end-heavy domains"),
    ),
    "numeric-compiled": (
        Slot("auto"),
        Slot("enhsp", 3.0, 1.0, "second configuration: the first runs Fast Downward on the bounded-integer "
                                "compilation, so ENHSP runs on the original numeric problem"),
    ),
    "numeric": (Slot("auto"),),
    "temporal": (Slot("auto"),),
}


def slot_for(kind: str, index: int) -> Slot | None:
    """Slot ``index`` (0-based) of ``kind``'s schedule, or None when the kind has fewer slots."""
    slots = SCHEDULE[kind]
    return slots[index] if 0 <= index < len(slots) else None


def stagger_s() -> float:
    """When the second slot starts (the same for every kind that has one: the parent cannot tell kinds)."""
    starts = {s[1].start_s for s in SCHEDULE.values() if len(s) > 1}
    assert len(starts) == 1, f"the second slots of the schedule start at different times: {starts}"
    return starts.pop()


def second_planner() -> str:
    """The classical second slot's planner (the label of the second job before its kind is known)."""
    return SCHEDULE["classical"][1].planner


def describe_auto() -> str:
    """What ``planner: "auto"`` does, from the schedule (the ``solve`` tool's description of it)."""
    second = {k: slot_for(k, 1) for k in KINDS}

    def raced(kind: str, how: str) -> str:
        s = second[kind]
        return f", {how} {s.planner}" if s is not None else ""

    return (f"'auto' picks Fast Downward for classical problems (raced after {stagger_s():g} s by "
            f"{second['classical'].planner}) and for bounded-integer ones (on their compilation"
            f"{raced('numeric-compiled', 'raced by')}), ENHSP (Tamer as fallback) for other numeric ones, "
            "Tamer for temporal ones")
