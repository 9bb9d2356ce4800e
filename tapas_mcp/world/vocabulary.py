"""The worlds' fact vocabulary as plain data (no pybullet, no logic): what each world observes.

A world computes its facts from geometry with a fixed set of predicates (``WORLD_PREDICATES``, in
the ``world_atom`` spelling of ``ops.replan``: lower case, ``-`` between words), each with the object
kinds of its arguments (the skill library's types: ``item``, ``surface``, ``container`` ...), and
observes them completely (closed world). A generated model names them its own way
(``on_surface(x, s)`` for the kitchen's ``(on x s)``, ``is_heated`` for ``heated``): the tables
below (spelling synonyms, token synonyms, filler words, restatements) are what the matching in
:mod:`tapas_mcp.planning.mapping.predicates` reads; the matching itself lives there, with the
rest of the mapping library.
"""

from __future__ import annotations

__all__ = ["FILLER", "PREDICATE_SYNONYMS", "RESTATED", "TOKEN_SYNONYMS", "WORLD_FACT_PREDICATES",
           "WORLD_PREDICATES"]

#: predicate (world_atom spelling) -> argument kinds, per world. The worlds observe these
#: completely (closed world): an atom of one of them that is not among the facts is false.
WORLD_PREDICATES: dict[str, dict[str, tuple[str, ...]]] = {
    "tabletop": {"on": ("block", "support"), "on-table": ("block",), "clear": ("block",), "holding": ("block",),
                 "handempty": (), "on-floor": ("block",)},
    "kitchen": {"near": ("location",), "is-open": ("container",), "closed": ("container",), "is-on": ("appliance",),
                "inside": ("item", "container"), "on": ("item", "surface"), "holding": ("item",), "handempty": (),
                "heated": ("item",)},
}
#: the predicate names only (``ops.replan`` uses them as the observed vocabulary of a world)
WORLD_FACT_PREDICATES: dict[str, frozenset[str]] = {w: frozenset(p) for w, p in WORLD_PREDICATES.items()}

#: other spellings of the worlds' predicates in domains (keys: ``tapas_mcp.vocab.normalise``, no separators)
PREDICATE_SYNONYMS: dict[str, str] = {
    "ontable": "on-table", "armempty": "handempty", "emptyhand": "handempty", "handfree": "handempty",
    "handisempty": "handempty", "isopen": "is-open", "opened": "is-open", "open": "is-open", "ison": "is-on",
    "switchedon": "is-on", "in": "inside", "isinside": "inside", "isheated": "heated", "hot": "heated",
    "isclosed": "closed", "onfloor": "on-floor", "isnear": "near", "held": "holding", "inhand": "holding",
    "grasped": "holding", "isholding": "holding", "gripperempty": "handempty", "handsfree": "handempty",
}

#: tokens of a model's predicate name read as a token of the worlds' names
TOKEN_SYNONYMS: dict[str, str] = {
    "in": "inside", "into": "inside", "within": "inside", "contained": "inside", "opened": "open",
    "hot": "heated", "warm": "heated", "warmed": "heated", "cooked": "heated", "held": "holding",
    "holds": "holding", "carrying": "holding", "carried": "holding", "atop": "on", "onto": "on", "upon": "on",
    "at": "near", "by": "near", "next": "near", "shut": "closed", "close": "closed", "free": "empty",
    "running": "on", "active": "on", "switched": "is", "turned": "is", "floor": "floor", "ontop": "on",
}
#: tokens that carry no meaning of their own in a predicate name
FILLER: frozenset[str] = frozenset({
    "is", "are", "be", "been", "has", "have", "the", "a", "an", "of", "to", "currently", "now", "state", "door",
    "top", "object", "obj", "thing", "agent", "robot", "me", "self", "person", "character", "located", "placed",
    "put", "status", "hand", "gripper", "arm"})
#: facts a world states in another shape: world -> {its predicate: (the vocabulary's predicate, the
#: object its missing last argument is)}; the tabletop says ``(on-table x)`` for ``(on x table)``
RESTATED: dict[str, dict[str, tuple[str, str]]] = {"tabletop": {"on-table": ("on", "table")}}
