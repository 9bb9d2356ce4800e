"""What the executor knows of a world (:class:`WorldView`: its skills, its named things and their
kinds) and how a plan argument names one of those things (:func:`match_object`)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from tapas_mcp.vocab import normalise, tokens
from tapas_mcp.world.models import SkillInfo, WorldState

__all__ = ["HOLDABLE", "WorldView", "fact_args", "match_object"]

#: names that exist in a world without being objects of its state list
_FIXED_NAMES: dict[str, dict[str, str]] = {
    "tabletop": {"table": "table"},
    "kitchen": {"table": "surface", "counter": "surface"},
}
#: parameter types that accept more than one object kind
_TYPE_ACCEPTS: dict[str, set[str]] = {
    "support": {"block", "table"},
    "place": {"container", "surface"},
}
_TYPE_NAMES: dict[str, set[str]] = {"appliance": {"microwave"}}
HOLDABLE = {"block", "item"}
_FILLER_TOKENS = {"block", "blocks", "obj", "object", "the", "a", "an", "item", "cube", "box", "thing"}


@dataclass
class WorldView:
    """What the executor knows of the world: its skills and its named things with their kinds."""

    world: str
    skills: list[SkillInfo]
    kinds: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, world: str, skills: Iterable[SkillInfo], state: WorldState | None = None) -> WorldView:
        kinds = dict(_FIXED_NAMES.get(world, {}))
        if state is not None:
            for o in state.objects:
                if o.kind != "agent":
                    kinds[o.name] = o.kind
        return cls(world=world, skills=list(skills), kinds=kinds)

    def skill(self, name: str) -> SkillInfo | None:
        """The skill of that name, else the one whose name is the same under :func:`tapas_mcp.vocab.normalise`."""
        return next((s for s in self.skills if s.name == name), None) or next(
            (s for s in self.skills if normalise(s.name) == normalise(name)), None)

    def names(self) -> list[str]:
        return sorted(self.kinds)

    def accepts(self, typ: str, name: str) -> bool:
        kind = self.kinds.get(name)
        if kind is None:
            return False
        if typ == "location":
            return True
        if typ in _TYPE_NAMES:
            return name in _TYPE_NAMES[typ]
        return kind == typ or kind in _TYPE_ACCEPTS.get(typ, set())

    def of_type(self, typ: str) -> list[str]:
        return [n for n in self.names() if self.accepts(typ, n)]

    def library_text(self) -> str:
        """The skill library as the executor's LLM reads it."""
        lines = []
        for s in self.skills:
            params = ", ".join(f"{p.name}: {p.type}" + ("?" if p.optional else "") for p in s.parameters)
            alias = f" (variant of {s.alias_of})" if s.alias_of else ""
            lines.append(f"- {s.name}({params}){alias}: {s.description}")
            if s.preconditions:
                lines.append(f"    needs: {', '.join(s.preconditions)}")
        objs = ", ".join(f"{n} ({k})" for n, k in sorted(self.kinds.items()))
        return "\n".join(lines) + f"\nObjects: {objs}"


def match_object(arg: Any, names: Iterable[str]) -> str | None:
    """The world object a plan argument names, or None.

    Case-insensitive; ``blue_block`` / ``block-blue`` / ``Blue Block`` -> ``blue``;
    ``fridge_305`` -> ``fridge``; ``kitchentable`` -> ``table`` (a world name contained in the
    argument, longest first). Internal arguments (``h0``, ``pos-0-1``) map to nothing.
    """
    names = list(names)
    if not isinstance(arg, str) or not arg.strip():
        return None
    v = normalise(arg)
    by_norm = {normalise(n): n for n in names}
    if v in by_norm:
        return by_norm[v]
    toks = [t for t in tokens(arg) if t not in _FILLER_TOKENS and not t.isdigit()]
    joined = "".join(toks)
    if joined in by_norm:
        return by_norm[joined]
    hits = [n for n in names if normalise(n) in toks]
    if len(hits) == 1:
        return hits[0]
    contained = sorted((n for n in names if len(normalise(n)) >= 3 and normalise(n) in v), key=lambda n: -len(n))
    if contained and (len(contained) == 1 or len(contained[0]) > len(contained[1])):
        return contained[0]
    return None


def fact_args(facts: Iterable[str], pred: str) -> list[list[str]]:
    out = []
    for f in facts:
        parts = f.strip("() ").split()
        if parts and parts[0] == pred:
            out.append(parts[1:])
    return out
