"""The planner table: every planner ``solve`` can name, one frozen row each.

A row says everything the rest of the package needs about a planner: its public name (the
``solve`` tool's ``planner`` values), the UP engine that runs it and that engine's parameters,
the problem kinds it handles, whether its plans are optimal, whether it runs a bounded-integer
compilation of a numeric problem (the classical Fast Downward configurations), whether it honours
a timeout. ``solver`` (choice, status, engine construction through ``_up.make_engine``),
``portfolio`` (the schedule's planner names), the ``solve`` tool's ``planner`` argument and
docs/PLANNING.md read this table; nothing else lists planners.

Adding a planner: append a row (and, for ``auto``, a place in ``solver.choose_planner`` or the
portfolio schedule).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

__all__ = ["Planner", "PLANNERS", "NAMES", "HMAX_SEARCH", "get", "known", "on_compilation"]

#: Eager best-first search ordered by h^max, ties broken by g + h^FF. Unlike lama-first it copes
#: with dead-end-heavy domains (all 20 LLM+P floortile problems, where lama-first needs > 2 min on p04).
HMAX_SEARCH = "eager(tiebreaking([hmax(),sum([g(),ff()])]))"


@dataclass(frozen=True)
class Planner:
    """One planner ``solve`` can run."""

    name: str  # public name (the solve tool's ``planner``)
    engine: str  # UP factory engine name
    summary: str  # one line: algorithm, guarantees, what it handles
    kinds: frozenset[str]  # problem kinds it handles: classical, numeric, temporal
    params: Mapping[str, str] = field(default_factory=dict, hash=False)  # default UP engine parameters (read-only)
    optimal: bool = False  # its plans are optimal (UP reports SATISFICING when there is no metric)
    classical_only: bool = False  # a numeric problem runs on its bounded-integer compilation
    honours_timeout: bool = True  # False: in-process, stopped only by the worker's wall clock

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))


_CLASSICAL = frozenset({"classical"})

PLANNERS: tuple[Planner, ...] = (
    Planner("fast-downward", "fast-downward", "Fast Downward, lama-first (satisficing; classical, action costs)",
            _CLASSICAL, classical_only=True),
    Planner("fast-downward-opt", "fast-downward-opt", "Fast Downward, A* with LM-cut (optimal; classical, action costs)",
            _CLASSICAL, optimal=True, classical_only=True),
    Planner("fast-downward-hmax", "fast-downward",
            "Fast Downward, eager best-first on h^max, ties by g+h^FF (satisficing; dead-end-heavy domains such as "
            "floortile)", _CLASSICAL, params={"fast_downward_search_config": HMAX_SEARCH}, classical_only=True),
    Planner("enhsp", "enhsp", "ENHSP (numeric and classical; Java)", frozenset({"classical", "numeric"})),
    Planner("tamer", "tamer", "Tamer (numeric, temporal, classical; in-process, ignores timeouts)",
            frozenset({"classical", "numeric", "temporal"}), honours_timeout=False),
)

#: the public names, in table order
NAMES: tuple[str, ...] = tuple(p.name for p in PLANNERS)
_BY_NAME = {p.name: p for p in PLANNERS}
assert len(_BY_NAME) == len(PLANNERS), "planner names must be unique"


def known(name: str) -> bool:
    return name in _BY_NAME


def get(name: str) -> Planner:
    """The row of ``name`` (KeyError for a name not in the table)."""
    return _BY_NAME[name]


def on_compilation(name: str) -> bool:
    """Does ``name`` run the bounded-integer compilation of a numeric problem (a classical-only planner)?"""
    p = _BY_NAME.get(name)
    return p is not None and p.classical_only
