"""The worlds' fact vocabulary as plain data (no pybullet), and how a model's predicate maps onto it.

A world computes its facts from geometry with a fixed set of predicates (``WORLD_PREDICATES``, in
the ``world_atom`` spelling of ``ops.replan``: lower case, ``-`` for ``_``), each with the object
kinds of its arguments (the skill library's types: ``item``, ``surface``, ``container`` ...). A
generated model names them its own way: ``on_surface(x, s)`` for the kitchen's ``(on x s)``,
``is_heated`` for ``heated``, ``door_open`` for ``is_open``, ``hand_free`` for ``handempty``.

:func:`canonical_predicate` handles spellings and a table of synonyms; :func:`match_predicate`
then matches by name tokens and argument kinds: a world predicate fits when its content tokens
(``on``) are among the model predicate's tokens (``on``, ``surface``), every other token of the
model's name is filler (``is``, ``door``, ``agent``) or names an argument's kind or type
(``surface``), the arities agree and every argument fits the world predicate's kind. Exactly one
fit is a match; several are ambiguous (no match, with the reason).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable

__all__ = [
    "WORLD_PREDICATES",
    "WORLD_FACT_PREDICATES",
    "canonical_predicate",
    "match_predicate",
    "predicate_tokens",
    "world_spelling",
]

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

#: other spellings of the worlds' predicates in domains (keys without separators)
_PREDICATE_SYNONYMS = {
    "ontable": "on-table", "armempty": "handempty", "emptyhand": "handempty", "handfree": "handempty",
    "handisempty": "handempty", "isopen": "is-open", "opened": "is-open", "open": "is-open", "ison": "is-on",
    "switchedon": "is-on", "in": "inside", "isinside": "inside", "isheated": "heated", "hot": "heated",
    "isclosed": "closed", "onfloor": "on-floor", "isnear": "near", "held": "holding", "inhand": "holding",
    "grasped": "holding", "isholding": "holding", "gripperempty": "handempty", "handsfree": "handempty",
}
_CANON = {p.replace("-", ""): p for ps in WORLD_FACT_PREDICATES.values() for p in ps}
_CANON.update(_PREDICATE_SYNONYMS)

#: tokens of a model's predicate name read as a token of the worlds' names
_TOKEN_SYNONYMS = {
    "in": "inside", "into": "inside", "within": "inside", "contained": "inside", "opened": "open",
    "hot": "heated", "warm": "heated", "warmed": "heated", "cooked": "heated", "held": "holding",
    "holds": "holding", "carrying": "holding", "carried": "holding", "atop": "on", "onto": "on", "upon": "on",
    "at": "near", "by": "near", "next": "near", "shut": "closed", "close": "closed", "free": "empty",
    "running": "on", "active": "on", "switched": "is", "turned": "is", "floor": "floor", "ontop": "on",
}
#: tokens that carry no meaning of their own in a predicate name
_FILLER = {"is", "are", "be", "been", "has", "have", "the", "a", "an", "of", "to", "currently", "now", "state",
           "door", "top", "object", "obj", "thing", "agent", "robot", "me", "self", "person", "character",
           "located", "placed", "put", "status", "hand", "gripper", "arm"}


def canonical_predicate(name: str) -> str:
    """A predicate name in the worlds' spelling (``on_table``/``ontable`` -> ``on-table``)."""
    n = name.strip().lower().replace("_", "-")
    return _CANON.get(n.replace("-", ""), n)


def predicate_tokens(name: str) -> list[str]:
    """``onSurface`` / ``on_surface`` / ``on-surface`` -> ['on', 'surface'] (synonyms applied)."""
    spaced = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", str(name))
    toks = [t for t in re.split(r"[^A-Za-z0-9]+", spaced.lower()) if t]
    return [_TOKEN_SYNONYMS.get(t, t) for t in toks]


def _content(world_pred: str) -> set[str]:
    return {t for t in predicate_tokens(world_pred) if t not in _FILLER}


def world_spelling(world: str, pred: str, args: list[str]) -> tuple[str, list[str]]:
    """The world's own spelling of an atom it would state differently: the tabletop says
    ``(on-table x)`` for ``(on x table)``."""
    if world == "tabletop" and pred == "on" and len(args) == 2 and args[1] == "table":
        return "on-table", [args[0]]
    return pred, args


def match_predicate(world: str, name: str, arity: int, fits: Callable[[int, str], bool] | None = None,
                    type_words: Iterable[str] = ()) -> tuple[str | None, str]:
    """(the world predicate for the model's predicate ``name``, how it was matched) or (None, why not).

    ``fits(i, kind)``: argument ``i`` may stand where the world predicate wants ``kind`` (by default
    anything fits); ``type_words``: the model's type names of the predicate's parameters, which may
    appear in its name (``on_surface ?s - surface``).
    """
    preds = WORLD_PREDICATES.get(world, {})
    fit = fits or (lambda i, kind: True)

    def kinds_fit(wp: str) -> bool:
        kinds = preds[wp]
        return len(kinds) == arity and all(fit(i, k) for i, k in enumerate(kinds))

    canon = canonical_predicate(name)
    misfit = None
    if canon in preds:
        if kinds_fit(canon):
            return canon, "same predicate" if canon == name else f"{name} is the world's {canon} (spelling/synonym)"
        misfit = f"{name} is the world's {canon}, but its arguments do not fit {canon}{preds[canon]}"
    toks = set(predicate_tokens(name))
    words = {w for t in type_words for w in predicate_tokens(t)}
    cands = []
    for wp, kinds in preds.items():
        content = _content(wp)
        if not content or not content <= toks:
            continue
        extra = toks - content
        allowed = _FILLER | words | {w for k in kinds for w in predicate_tokens(k)}
        if wp != canon and extra <= allowed and kinds_fit(wp):
            cands.append(wp)
    if len(cands) == 1:
        return cands[0], f"{name} -> {cands[0]} (name tokens, argument kinds)"
    if cands:
        return None, f"{name} matches several world predicates ({', '.join(sorted(cands))})"
    if misfit:
        return None, misfit
    return None, f"the {world} world has no predicate for {name} (it observes {', '.join(sorted(preds))})"
