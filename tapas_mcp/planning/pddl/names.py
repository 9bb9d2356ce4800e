"""The names the normaliser changed, and the map back to the names the user wrote.

UP has one namespace for types, fluents, actions and objects and no ``either`` types, so
:mod:`tapas_mcp.planning.pddl.normalize` renames some elements; a :class:`NameMap` maps each internal
(UP) name back to the original PDDL name, so plans and messages use the user's names. A problem read
by :func:`tapas_mcp.planning.pddl_io.load_pddl` carries its map (:func:`names_of`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

__all__ = ["NameMap", "attach_names", "names_of"]

_NAMES_ATTR = "_tapas_pddl_names"


@dataclass
class NameMap:
    """Internal (UP) names -> original PDDL names, for names the normaliser changed."""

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


def attach_names(problem: Any, names: NameMap) -> None:
    """Attach ``names`` to a UP problem read from normalised PDDL (read back by :func:`names_of`)."""
    setattr(problem, _NAMES_ATTR, names)


def names_of(problem: Any) -> NameMap:
    """The :class:`NameMap` attached to a problem read by ``pddl_io.load_pddl`` (empty otherwise)."""
    return getattr(problem, _NAMES_ATTR, None) or NameMap()
