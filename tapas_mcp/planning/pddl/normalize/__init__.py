"""Normalisation: PDDL that is legal (or that a benchmark relies on) but that UP 1.3 rejects is
rewritten, layout-preserving where possible (edits keep line numbers so UP's error positions still
point at the user's lines), each rewrite explained in ``notes``. Everything is lower-cased (PDDL is
case-insensitive; UP lower-cases too).

The passes, in order, each returning its edits and notes (:class:`~.base.Step`):

1. :mod:`.declarations`: limits, duplicates, repeated parameter names, undeclared types;
2. :mod:`.constants`: constants the domain uses but only the problem declares move to the domain;
3. :mod:`.clashes`: names shared by different kinds of element (UP has one namespace);
4. :mod:`.either`: ``(either ...)`` types (widened in predicates, expanded in actions).

The :class:`~tapas_mcp.planning.pddl.names.NameMap` of the result maps the internal names back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tapas_mcp.planning.pddl.decls import parse_domain, parse_problem
from tapas_mcp.planning.pddl.names import NameMap
from tapas_mcp.planning.pddl.normalize.base import Doc, Edits, blank_decls, formula_atoms
from tapas_mcp.planning.pddl.normalize.clashes import rename_clashes
from tapas_mcp.planning.pddl.normalize.constants import move_constants
from tapas_mcp.planning.pddl.normalize.declarations import MAX_DECLARATIONS, MAX_OBJECTS, check_limits, declare
from tapas_mcp.planning.pddl.normalize.either import expand_actions, widen_fluent_params
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES, Source, clean_text

__all__ = ["MAX_DECLARATIONS", "MAX_OBJECTS", "NormalizedPDDL", "normalize_pddl"]


@dataclass(frozen=True)
class NormalizedPDDL:
    """PDDL rewritten so UP can parse it; ``notes`` say what changed and why; ``names`` maps back."""

    domain: str
    problem: str | None
    notes: list[str] = field(default_factory=list)
    names: NameMap = field(default_factory=NameMap)


def normalize_pddl(domain: str | bytes, problem: str | bytes | None = None, *,
                   max_bytes: int = DEFAULT_MAX_BYTES, max_objects: int = MAX_OBJECTS) -> NormalizedPDDL:
    """Check and rewrite a domain (and optional problem) so that UP's PDDLReader accepts it.

    Raises :class:`~tapas_mcp.errors.PDDLError` for hostile or malformed input (the hygiene limits of
    :mod:`tapas_mcp.planning.pddl.sexpr`, the passes above). The returned texts are lower-cased and
    keep the original line numbers except where constants are added or actions expanded (said in
    ``notes``).
    """
    dsrc = Source(clean_text(domain, "domain", max_bytes), "domain")
    dom = parse_domain(dsrc)
    psrc = prob = None
    if problem is not None:
        psrc = Source(clean_text(problem, "problem", max_bytes), "problem")
        prob = parse_problem(psrc)
    doc = Doc(dsrc, dom, psrc, prob)

    limits = check_limits(doc, max_objects)
    declared, tables, drop_objects = declare(doc)
    dom_atoms, prob_atoms = formula_atoms(doc)
    moved_step, moved = move_constants(doc, tables, dom_atoms)
    tables = tables.with_constants(moved)
    drop_objects += [o for o in (prob.objects if prob else ()) if o.name.text in moved]
    clash_step, ren = rename_clashes(doc, tables, dom_atoms, prob_atoms)
    widened = widen_fluent_params(doc, tables, ren.types)
    steps = [limits, declared, moved_step, clash_step, widened]
    expanded, actions = expand_actions(doc, ren.types, set(ren.used), [e for s in steps for e in s.domain])
    steps.append(expanded)

    names = NameMap(actions=actions, objects={v: k for k, v in ren.objects.items()},
                    fluents={v: k for k, v in ren.fluents.items()}, types={v: k for k, v in ren.types.items()})
    dedits = Edits(dsrc.text, [e for s in steps for e in s.domain])
    problem_edits = [e for s in steps for e in s.problem]
    if drop_objects:
        problem_edits[:0] = blank_decls(prob.objects, drop_objects)
    # lower-case the untouched text too (PDDL is case-insensitive; edits are lower-case already)
    dtext = dedits.apply().lower()
    ptext = Edits(psrc.text, problem_edits).apply().lower() if psrc else None
    return NormalizedPDDL(dtext, ptext, [n for s in steps for n in s.notes], names)
