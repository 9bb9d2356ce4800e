"""A model's predicate mapped onto a world's vocabulary: by spelling, by name tokens and kinds, by extension.

The worlds' tables are data (:mod:`tapas_mcp.world.vocabulary`); the matching is here, with the
rest of the mapping library, and serves the Validator's goal check (``agents.validator``) and
re-planning from observed facts (``ops.replan``):

* :func:`canonical_predicate`: spellings and a table of synonyms (``on_table``/``ontable`` ->
  ``on-table``), names compared with :func:`tapas_mcp.vocab.normalise`;
* :func:`match_predicate`: a world predicate fits when its content tokens (``on``) are among the
  model predicate's tokens (``on``, ``surface``), every other token of the model's name is filler
  (``is``, ``door``, ``agent``) or names an argument's kind or type (``surface``), the arities
  agree and every argument fits the world predicate's kind. Exactly one fit is a match; several
  are ambiguous (no match, with the reason);
* :func:`match_by_extension`: when no name fits, what the predicates *say*: a model predicate
  corresponds to the world predicate, or to a union over a type split (``item_at(x, p)``:
  ``inside`` for containers, ``on`` for surfaces, chosen by the kind of the object at one
  argument), whose facts agree with the model's facts in a state both describe (the model's
  initial state and the world's reset state). Every object the model's parameters range over must
  fit the candidate's argument kinds; the facts must agree exactly (closed world, at least one
  fact); two agreeing candidates are ambiguous and refused.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from tapas_mcp.errors import PDDLError
from tapas_mcp.planning.pddl.sexpr import flat_atom, read_sexprs
from tapas_mcp.vocab import normalise, tokens
from tapas_mcp.world.vocabulary import (
    FILLER,
    PREDICATE_SYNONYMS,
    RESTATED,
    TOKEN_SYNONYMS,
    WORLD_FACT_PREDICATES,
    WORLD_PREDICATES,
)

__all__ = ["Extension", "canonical_predicate", "match_by_extension", "match_predicate", "predicate_tokens",
           "world_spelling", "world_tuples"]

_CANON = {normalise(p): p for ps in WORLD_FACT_PREDICATES.values() for p in ps}
_CANON.update(PREDICATE_SYNONYMS)


def canonical_predicate(name: str) -> str:
    """A predicate name in the worlds' spelling (``on_table``/``ontable``/``onTable`` -> ``on-table``;
    a name the worlds do not know: :func:`tapas_mcp.vocab.normalise` with ``-``)."""
    return _CANON.get(normalise(name), normalise(name, "-"))


def predicate_tokens(name: str) -> list[str]:
    """``onSurface`` / ``on_surface`` / ``on-surface`` -> ['on', 'surface'] (token synonyms applied)."""
    return [TOKEN_SYNONYMS.get(t, t) for t in tokens(name)]


def _content(world_pred: str) -> set[str]:
    return {t for t in predicate_tokens(world_pred) if t not in FILLER}


def world_spelling(world: str, pred: str, args: list[str]) -> tuple[str, list[str]]:
    """The world's own spelling of an atom it would state differently: the tabletop says
    ``(on-table x)`` for ``(on x table)``."""
    for own, (pred_as, last) in RESTATED.get(world, {}).items():
        if pred == pred_as and len(args) == 2 and args[1] == last:
            return own, [args[0]]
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
        allowed = FILLER | words | {w for k in kinds for w in predicate_tokens(k)}
        if wp != canon and extra <= allowed and kinds_fit(wp):
            cands.append(wp)
    if len(cands) == 1:
        return cands[0], f"{name} -> {cands[0]} (name tokens, argument kinds)"
    if cands:
        return None, f"{name} matches several world predicates ({', '.join(sorted(cands))})"
    if misfit:
        return None, misfit
    return None, f"the {world} world has no predicate for {name} (it observes {', '.join(sorted(preds))})"


@dataclass(frozen=True)
class Extension:
    """A model predicate's world counterpart found by extension: one world predicate (``split`` None)
    or a union whose member is chosen by the kind of the object at argument ``split``."""

    predicate: str  # the model's predicate name
    members: tuple[tuple[str, str], ...]  # (kind at ``split``, world predicate); one pair with split None
    split: int | None
    agree: int
    total: int

    def world_predicate(self, args: Sequence[str], fits: Callable[[str, str], bool]) -> str | None:
        """The world predicate an atom over ``args`` (world objects) stands for, or None (no member fits)."""
        if self.split is None:
            return self.members[0][1]
        if self.split >= len(args):
            return None
        hits = [wp for kind, wp in self.members if fits(kind, args[self.split])]
        return hits[0] if len(hits) == 1 else None

    def label(self) -> str:
        """``inside for containers, on for surfaces (by argument 2)``, or the one world predicate."""
        if self.split is None:
            return self.members[0][1]
        return ", ".join(f"{wp} for {kind}s" for kind, wp in self.members) + f" (by argument {self.split + 1})"

    def describe(self) -> str:
        return f"{self.predicate} -> {self.label()} by extension: {self.agree}/{self.total} initial facts agree"


def world_tuples(world: str, facts: Iterable[str]) -> dict[str, set[tuple[str, ...]]]:
    """World facts by predicate, read back into the vocabulary's shape (the tabletop's
    ``(on-table x)`` is also ``(on x table)``)."""
    out: dict[str, set[tuple[str, ...]]] = {}
    for f in facts:
        try:
            _, forms = read_sexprs(str(f), label="fact")
        except PDDLError:
            continue  # not an atom: it says nothing of a predicate
        parts = flat_atom(forms[0]) if len(forms) == 1 else None
        if parts is None:
            continue
        head, args = canonical_predicate(parts[0]), tuple(parts[1])
        out.setdefault(head, set()).add(args)
        restated = RESTATED.get(world, {}).get(head)
        if restated is not None and len(args) == 1:
            out.setdefault(restated[0], set()).add((args[0], restated[1]))
    return out


def match_by_extension(world: str, predicate: str, model_facts: Iterable[Sequence[str]],
                       domain: Sequence[Iterable[str]], world_facts: Iterable[str],
                       fits: Callable[[str, str], bool]) -> tuple[Extension | None, str]:
    """(the correspondence of the model's ``predicate`` found by extension, how) or (None, why not).

    ``model_facts``: the argument tuples of its atoms in the model's initial state, in the world's
    object names; ``domain``: per parameter, the world objects its model objects map onto;
    ``world_facts``: the world's facts in the same state (``(inside pie fridge)``, in the
    vocabulary's spelling); ``fits(kind, obj)``: the world object may stand where a world predicate
    wants ``kind``. Candidates are every world predicate of the arity whose kinds fit the whole
    domain, and every union of two or more whose kinds at one argument split that argument's
    domain (each object fits exactly one member; each member is used). A candidate agrees when its
    facts over the domain are exactly the model's (and there is at least one).
    """
    preds = WORLD_PREDICATES.get(world, {})
    arity = len(domain)
    model = {tuple(a) for a in model_facts if len(a) == arity}
    dom = [set(d) | {a[i] for a in model} for i, d in enumerate(domain)]
    facts = world_tuples(world, world_facts)
    same = [wp for wp, kinds in preds.items() if len(kinds) == arity]

    def fits_all(wp: str, skip: int | None = None) -> bool:
        return all(fits(k, o) for i, k in enumerate(preds[wp]) if i != skip for o in dom[i])

    cands: list[tuple[tuple[tuple[str, str], ...], int | None]] = [
        (((preds[wp][0] if arity else "", wp),), None) for wp in same if fits_all(wp)]
    for j in range(arity):
        for size in range(2, len(same) + 1):
            for group in itertools.combinations(same, size):
                if not all(fits_all(wp, skip=j) for wp in group):
                    continue
                chosen = [[wp for wp in group if fits(preds[wp][j], o)] for o in dom[j]]
                if all(len(c) == 1 for c in chosen) and {c[0] for c in chosen} == set(group):
                    cands.append((tuple((preds[wp][j], wp) for wp in group), j))

    agreeing: list[Extension] = []
    scores: list[str] = []
    for members, split in cands:
        ext = Extension(predicate, members, split, 0, 0)
        mine = {args for _, wp in members for args in facts.get(wp, ())
                if len(args) == arity and all(a in dom[i] for i, a in enumerate(args))
                and ext.world_predicate(args, fits) == wp}
        agree, total = len(mine & model), len(mine | model)
        label = members[0][1] if split is None else "|".join(wp for _, wp in members)
        scores.append(f"{label}: {agree}/{total}")
        if total and agree == total:
            agreeing.append(Extension(predicate, members, split, agree, total))
    if len(agreeing) == 1:
        return agreeing[0], agreeing[0].describe()
    if agreeing:
        return None, (f"{predicate}: by extension ambiguous, several world predicates agree with the initial facts ("
                      + "; ".join(e.label() for e in agreeing) + ")")
    if not model:
        return None, f"{predicate}: no initial fact of the model to compare with the world's"
    if not cands:
        return None, f"{predicate}: no world predicate's argument kinds fit the objects it ranges over"
    return None, f"{predicate}: by extension no world predicate agrees with the initial facts ({', '.join(scores)})"
