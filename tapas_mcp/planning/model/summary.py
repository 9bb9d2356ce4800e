"""A built problem described (:func:`summarize`, the ``ModelSummary`` the tools return) and
exported to PDDL (:func:`to_pddl`)."""

from __future__ import annotations

import logging
from typing import Any

# UP is imported eagerly: the sandbox preloads this package in its zygote, and after hardening a
# child may no longer read files, so nothing may be imported lazily on the job path.
from unified_planning.io import PDDLWriter
from unified_planning.model import Problem as _UPProblem
from unified_planning.model.fluent import get_all_fluent_exp

from tapas_mcp.planning._up import quiet_env
from tapas_mcp.planning.model.common import action_parts, is_numeric_type, type_str
from tapas_mcp.planning.numeric import add_bound_preconditions
from tapas_mcp.results import ActionInfo, FluentInfo, ModelSummary, ObjectInfo, Param, TypeInfo

__all__ = ["MAX_LISTED", "summarize", "to_pddl"]

log = logging.getLogger(__name__)

MAX_LISTED = 200  # cap for listed initial values / goals / objects in a summary


def _capped(items: list[str], cap: int = MAX_LISTED) -> list[str]:
    if len(items) <= cap:
        return items
    return items[:cap] + [f"... {len(items) - cap} more"]


def summarize(problem: Any) -> ModelSummary:
    """Compact, JSON-ready description of a UP problem (types, fluents, actions, objects, init, goals, features)."""
    types = [TypeInfo(name=t.name, parent=t.father.name if t.father is not None else None) for t in problem.user_types]
    defaults = problem.fluents_defaults
    fluents = [
        FluentInfo(name=f.name, type=type_str(f.type),
                   params=[Param(name=p.name, type=type_str(p.type)) for p in f.signature],
                   default=str(defaults[f]) if f in defaults else None)
        for f in problem.fluents
    ]
    actions = []
    for a in problem.actions:
        conds, effs = action_parts(a)
        pre = [f"{lbl}: {c}" if lbl else str(c) for lbl, c in conds]
        duration = getattr(a, "duration", None)
        if duration is not None:
            pre.insert(0, f"duration {duration}")
        actions.append(ActionInfo(
            name=a.name, params=[Param(name=p.name, type=type_str(p.type)) for p in a.parameters],
            preconditions=pre, effects=[f"{lbl}: {e}" if lbl else str(e) for lbl, e in effs]))
    objects = [ObjectInfo(name=o.name, type=type_str(o.type)) for o in problem.all_objects]
    if len(objects) > MAX_LISTED * 5:
        extra = len(objects) - MAX_LISTED * 5
        objects = objects[: MAX_LISTED * 5] + [ObjectInfo(name=f"... {extra} more", type="")]
    init = []
    for fe, v in problem.explicit_initial_values.items():
        d = defaults.get(fe.fluent())
        if d is None and v.is_false():
            continue  # closed world: unset bool == false
        if d is not None and d == v:
            continue
        init.append(f"{fe} := {v}")
    goals = [str(g) for g in problem.goals]
    features: list[str] = []
    try:
        kind = problem.kind
        features = sorted(kind.features)
        numeric = bool(kind.has_int_fluents() or kind.has_real_fluents())
    except Exception as exc:  # noqa: BLE001 - broken problems still get a summary
        log.debug("problem.kind failed: %r", exc)
        numeric = any(is_numeric_type(f.type) for f in problem.fluents)
    return ModelSummary(name=problem.name, types=types, fluents=fluents, actions=actions, objects=objects,
                        initial_values=_capped(init), goals=_capped(goals), features=features, numeric=numeric)


def to_pddl(problem: Any) -> tuple[str, str]:
    """(domain, problem) PDDL text via UP's PDDLWriter.

    Works on a clone: UP's ``initial_values`` (used by the writer) writes the defaults into the
    problem's explicit initial values, which would change later summaries. Declared bounds of
    numeric fluents become preconditions (PDDL has no bounded types; see
    :func:`~tapas_mcp.planning.numeric.add_bound_preconditions`).
    """
    quiet_env()
    clone = problem.clone()
    add_bound_preconditions(clone)
    if type(clone) is _UPProblem:
        clone.__class__ = _ClosedWorldProblem
    writer = PDDLWriter(clone)
    return writer.get_domain(), writer.get_problem()


class _ClosedWorldProblem(_UPProblem):  # type: ignore[misc]
    """A Problem whose ``initial_values`` skips ground atoms of bool fluents defaulting to false.

    UP's PDDLWriter enumerates every ground atom of every fluent with a default (e.g. 62,500 for a
    2-ary fluent over 250 objects) only to drop the false ones; PDDL is closed-world, so the output
    is identical without them and large problems export in a fraction of the time.
    """

    @property
    def initial_values(self):  # type: ignore[override]
        res = dict(self.explicit_initial_values)
        for f in self.fluents:
            d = self.fluents_defaults.get(f)
            if d is None or (d.is_bool_constant() and d.is_false()):
                continue
            for fe in get_all_fluent_exp(self, f):
                res.setdefault(fe, d)
        return res
