"""Names first: actions, objects and types of a generated model matched to the ground truth's by name.

Built on :mod:`tapas_mcp.vocab` (the one tokeniser and normaliser). On top of it the mapping's own
rules: :func:`words` leaves out stop words (``to``, ``on``, ``from`` ...) and a plural ``s``, so
``put_wheel_on_hub`` and ``put-wheel`` share their words; actions match normalised-equal first,
then by one name's words containing the other's (best Jaccard overlap first); objects match
case-insensitively, then with ``-`` = ``_`` (and camelCase split), then with every separator
removed, each only when it is unambiguous (``tile_1-1`` stays apart from ``tile_11``).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable

from tapas_mcp.planning.mapping.info import GroundTruthInfo
from tapas_mcp.vocab import normalise, tokens

__all__ = ["STOP_WORDS", "action_candidates", "affinity", "gt_action_candidates", "object_map", "type_matches",
           "words"]

STOP_WORDS = frozenset({"to", "from", "the", "a", "an", "on", "onto", "in", "into", "at", "of", "with", "by", "for"})


@functools.lru_cache(maxsize=8192)
def words(name: str) -> frozenset[str]:
    """The words of a name that carry its meaning: :func:`tapas_mcp.vocab.tokens` without stop
    words, a plural ``s`` dropped (``fillShotGlasses`` -> fill, shot, glasse; ``put_wheel_on_hub`` ->
    put, wheel, hub)."""
    out = set()
    for w in tokens(name):
        if w in STOP_WORDS:
            continue
        out.add(w[:-1] if len(w) > 3 and w.endswith("s") and not w.endswith("ss") else w)
    return frozenset(out)


def action_candidates(action: str, names: Iterable[str]) -> tuple[list[str], list[tuple[str, float]]]:
    """(the names normalised equal to ``action``, sorted; the others whose words contain or are
    contained in the action's, with their Jaccard overlap, best first)."""
    norm, mine = normalise(action), words(action)
    exact, scored = [], []
    for g in names:
        if normalise(g) == norm:
            exact.append(g)
            continue
        theirs = words(g)
        if mine and theirs and (theirs <= mine or mine <= theirs):
            scored.append((g, len(mine & theirs) / len(mine | theirs)))
    return sorted(exact), sorted(scored, key=lambda t: (-t[1], t[0]))


def gt_action_candidates(action: str, gt: GroundTruthInfo) -> list[tuple[str, str, float]]:
    """(gt action, 'exact'|'tokens', score) best first: the exact matches only, when there are some."""
    exact, scored = action_candidates(action, gt.actions)
    if exact:
        return [(g, "exact", 1.0) for g in exact]
    return [(g, "tokens", score) for g, score in scored]


def object_map(names: set[str], gt: GroundTruthInfo) -> tuple[dict[str, str], list[str]]:
    """Generated object names -> ground-truth objects; the names that match none."""
    exact = {o.lower(): o for o in gt.objects}
    dashed: dict[str, list[str]] = {}
    stripped: dict[str, list[str]] = {}
    for o in gt.objects:
        dashed.setdefault(normalise(o, "_"), []).append(o)
        stripped.setdefault(normalise(o), []).append(o)
    out, missing = {}, []
    for n in sorted(names):
        low = n.lower()
        if low in exact:
            out[n] = exact[low]
        elif len(dashed.get(normalise(n, "_"), [])) == 1:
            out[n] = dashed[normalise(n, "_")][0]
        elif len(stripped.get(normalise(n), [])) == 1:
            out[n] = stripped[normalise(n)][0]
        else:
            missing.append(n)
    return out, missing


def _digits(name: str) -> tuple[str, ...]:
    return tuple(re.findall(r"\d+", name))


def affinity(gen: str, gt: str) -> int:
    """How much two object names have in common (shared numbers and words): ties only."""
    score = 2 if _digits(gen) and _digits(gen) == _digits(gt) else 0
    return score + len(_letters(gen) & _letters(gt))


@functools.lru_cache(maxsize=4096)
def _letters(name: str) -> frozenset[str]:
    return frozenset({re.sub(r"\d+", "", t) for t in words(name)} - {""})


def type_matches(gen_type: str, gt_types: set[str]) -> str | None:
    """The ground-truth type a generated type names (normalised equal, else the same words)."""
    if gen_type == "object":
        return "object"
    n = normalise(gen_type)
    for t in sorted(gt_types):
        if normalise(t) == n:
            return t
    mine = words(gen_type)
    for t in sorted(gt_types):
        theirs = words(t)
        if mine and theirs and (mine <= theirs or theirs <= mine):
            return t
    return None
