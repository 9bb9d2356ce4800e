"""The names the normaliser changed, and the map back to the names the user wrote.

UP has one namespace for types, fluents, actions and objects and no ``either`` types, so
:mod:`tapas_mcp.planning.pddl.normalize` renames some elements; a :class:`NameMap` maps each internal
(UP) name back to the original PDDL name, so plans and messages use the user's names.

The map is part of the rewrite's result, never state on the UP problem (the way UP's compilers return a
``CompilerResult`` with ``map_back_action_instance``): :func:`tapas_mcp.planning.pddl_io.load_pddl` returns
a :class:`~tapas_mcp.planning.pddl_io.ParsedPDDL` (problem, ``names``, ``notes``), and the caller passes
``names=`` to whatever reports plans or messages in the user's names (``solver.solve_problem``,
``validate.validate_plan``, ``simulate.simulate``, ``mapping.steps.GroundModel`` ...). A problem built
from code has no renames: the empty map (:data:`NO_NAMES`) is the default.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

__all__ = ["NO_NAMES", "NameMap"]


@dataclass(frozen=True)
class NameMap:
    """Internal (UP) names -> original PDDL names, for names the normaliser changed (read-only)."""

    actions: dict[str, str] = field(default_factory=dict)
    objects: dict[str, str] = field(default_factory=dict)
    fluents: dict[str, str] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)

    def action(self, internal: str) -> str:
        return self.actions.get(internal, internal)

    def obj(self, internal: str) -> str:
        return self.objects.get(internal, internal)

    def internal_actions(self, original: str) -> list[str]:
        """Internal action names for an original name (several when ``either`` was expanded)."""
        found = [k for k, v in self.actions.items() if v == original]
        return found or [original]

    def internal_object(self, original: str) -> str:
        for k, v in self.objects.items():
            if v == original:
                return k
        return original

    def display(self, text: str) -> str:
        """Rewrite internal names in a message (e.g. a goal 'up-p(a, b)') to the original ones."""
        mapping = {**self.types, **self.fluents, **self.objects, **self.actions}
        if not mapping:
            return text
        pat = re.compile(r"(?<![\w-])(" + "|".join(re.escape(k) for k in sorted(mapping, key=len, reverse=True)) + r")(?![\w-])")
        return pat.sub(lambda m: mapping[m.group(1)], text)

    def to_dict(self) -> dict[str, dict[str, str]]:
        return {"actions": dict(self.actions), "objects": dict(self.objects),
                "fluents": dict(self.fluents), "types": dict(self.types)}

    @classmethod
    def from_dict(cls, data: dict | None) -> "NameMap":
        data = data or {}
        return cls(**{k: dict(data.get(k) or {}) for k in ("actions", "objects", "fluents", "types")})

    def map_back_action_instance(self, ai: Any) -> tuple[str, list[str]]:
        """A UP action instance of the renamed problem -> (original action name, original argument names)."""
        return self.action(ai.action.name), [self.obj(p.object().name) if p.is_object_exp() else str(p)
                                              for p in ai.actual_parameters]


#: the map of a problem nothing renamed (one built from code)
NO_NAMES = NameMap()
