"""PDDL text in and out: untrusted PDDL read into a UP problem, a UP problem written back.

Untrusted PDDL goes through three steps:

1. **Hygiene** (:mod:`tapas_mcp.planning.pddl.sexpr`, the one s-expression reader; the structure
   pass of :mod:`tapas_mcp.planning.pddl.decls`): size cap, no NUL bytes, strict UTF-8
   (a BOM is stripped), balanced parentheses, nesting depth <= ``MAX_DEPTH``, and (after the
   structure pass) at most ``max_objects`` objects + constants and at most ``MAX_DECLARATIONS``
   types, predicates, functions and actions each. All of this runs *before* UP's pyparsing
   grammar, which is recursive (60 levels -> ``RecursionError``), quadratic in the number of
   objects (50k objects ~ 1 min) and slow on huge declaration lists (10k unused predicates > 20 s).
2. **Normalisation** (:func:`tapas_mcp.planning.pddl.normalize.normalize_pddl`, one module per
   pass): PDDL that is legal but that UP 1.3 rejects is rewritten, each rewrite explained in notes.
3. **Parsing** (:func:`load_pddl`, :func:`parse_pddl`) with UP's ``PDDLReader`` in a quiet
   environment; every failure becomes :class:`tapas_mcp.errors.PDDLError` with a short message
   (line/column when known, :mod:`tapas_mcp.planning.pddl.explain`).

:func:`load_pddl` returns a :class:`ParsedPDDL`: the UP problem with the rewrite's map back
(``names``, a :class:`~tapas_mcp.planning.pddl.names.NameMap` of internal UP names -> the original PDDL
names) and its ``notes``; callers pass ``names=parsed.names`` on to where plans and messages are reported,
so plans speak the names the user wrote. Nothing is attached to the UP problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning._up import quiet_env, silence
from tapas_mcp.planning.pddl.explain import up_error
from tapas_mcp.planning.pddl.names import NameMap
from tapas_mcp.planning.pddl.normalize import MAX_OBJECTS, NormalizedPDDL, normalize_pddl
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES

__all__ = ["ParsedPDDL", "load_pddl", "parse_pddl", "write_pddl"]


@dataclass(frozen=True)
class ParsedPDDL:
    """The result of reading (normalising, then parsing) PDDL: the UP ``problem``, the normalised texts and
    their notes (``normalized``) and the map back of the normaliser's renames (``names``)."""

    problem: Any  # unified_planning.model.Problem
    normalized: NormalizedPDDL

    @property
    def names(self) -> NameMap:
        """Internal (UP) names -> the names the user wrote (pass it as ``names=`` to solve, validate ...)."""
        return self.normalized.names

    @property
    def notes(self) -> list[str]:
        return self.normalized.notes


def load_pddl(domain: str | bytes, problem: str | bytes | None = None, *, max_bytes: int = DEFAULT_MAX_BYTES,
              max_objects: int = MAX_OBJECTS, env: Any = None) -> ParsedPDDL:
    """Normalise and parse; returns the UP problem together with the :class:`NormalizedPDDL`."""
    # UP's reader (heavy) is imported on first use: this module is imported by the layers above too
    from unified_planning.io import PDDLReader

    norm = normalize_pddl(domain, problem, max_bytes=max_bytes, max_objects=max_objects)
    reader = PDDLReader(env if env is not None else quiet_env())
    try:
        up_problem = reader.parse_problem_string(norm.domain, norm.problem)
    except PDDLError:
        raise
    except Exception as exc:  # pyparsing, UP definition/type errors, RecursionError, ...
        raise up_error(exc, norm) from None
    return ParsedPDDL(up_problem, norm)


def parse_pddl(domain: str | bytes, problem: str | bytes | None = None, *, max_bytes: int = DEFAULT_MAX_BYTES,
               max_objects: int = MAX_OBJECTS, env: Any = None) -> Any:
    """Parse PDDL (after ``normalize_pddl``) into a ``unified_planning.model.Problem``.

    Raises :class:`PDDLError` with a short, LLM-readable message. Without ``problem`` an
    incomplete problem (domain only) is returned. The problem alone: for the map back of renamed
    names use :func:`load_pddl` (its ``names``).
    """
    return load_pddl(domain, problem, max_bytes=max_bytes, max_objects=max_objects, env=env).problem


def write_pddl(problem: Any) -> tuple[str, str]:
    """(domain_text, problem_text) of a UP problem, via UP's PDDLWriter (internal names)."""
    from unified_planning.io import PDDLWriter  # heavy (UP): on first use, as in load_pddl

    silence(problem.environment)
    w = PDDLWriter(problem)
    return w.get_domain(), w.get_problem()
