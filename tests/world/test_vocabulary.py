"""A model's predicate names mapped onto the worlds' vocabulary (world.vocabulary: the data;
planning.mapping.predicates: the matching; no pybullet)."""

from __future__ import annotations

import pytest

from tapas_mcp.planning.mapping.predicates import match_by_extension, match_predicate, world_spelling
from tapas_mcp.world.vocabulary import WORLD_FACT_PREDICATES, WORLD_PREDICATES


@pytest.mark.parametrize("world,name,arity,expected", [
    ("kitchen", "on_surface", 2, "on"), ("kitchen", "onSurface", 2, "on"), ("kitchen", "is_heated", 1, "heated"),
    ("kitchen", "door_open", 1, "is-open"), ("kitchen", "door_closed", 1, "closed"),
    ("kitchen", "appliance_on", 1, "is-on"), ("kitchen", "hand_free", 0, "handempty"),
    ("kitchen", "in_hand", 1, "holding"), ("kitchen", "in", 2, "inside"), ("kitchen", "on", 1, "is-on"),
    ("tabletop", "on_top_of", 2, "on"), ("tabletop", "is_clear", 1, "clear"), ("tabletop", "ontable", 1, "on-table"),
    ("tabletop", "arm_empty", 0, "handempty"), ("tabletop", "gripper_empty", 0, "handempty"),
])
def test_names_map_by_spelling_synonyms_and_tokens(world, name, arity, expected):
    got, how = match_predicate(world, name, arity)
    assert got == expected, how


@pytest.mark.parametrize("world,name,arity,why", [
    ("kitchen", "has_colour", 2, "no predicate"),
    ("kitchen", "on_surface", 1, "no predicate"),  # arity decides
    ("tabletop", "heated", 1, "no predicate"),  # the tabletop has no heat
])
def test_no_match_says_why(world, name, arity, why):
    got, how = match_predicate(world, name, arity)
    assert got is None and why in how


def test_argument_kinds_decide():
    # (on x s) wants an item and a surface: a container in second place does not fit
    fits = {0: {"item"}, 1: {"container"}}
    got, _ = match_predicate("kitchen", "on_surface", 2, fits=lambda i, kind: kind in fits[i])
    assert got is None
    got, _ = match_predicate("kitchen", "item_in", 2, fits=lambda i, kind: kind in fits[i])
    assert got == "inside"


def test_type_words_may_appear_in_the_name():
    got, _ = match_predicate("kitchen", "on_furniture", 2)
    assert got is None
    got, how = match_predicate("kitchen", "on_furniture", 2, type_words=["food", "furniture"])
    assert got == "on" and "name tokens" in how


def test_vocabulary_shapes_and_spelling():
    assert set(WORLD_FACT_PREDICATES) == set(WORLD_PREDICATES) == {"tabletop", "kitchen"}
    assert all(set(WORLD_FACT_PREDICATES[w]) == set(WORLD_PREDICATES[w]) for w in WORLD_PREDICATES)
    assert world_spelling("tabletop", "on", ["red", "table"]) == ("on-table", ["red"])
    assert world_spelling("kitchen", "on", ["pie", "table"]) == ("on", ["pie", "table"])


# ---- correspondence by extension: the model's initial facts against the world's reset facts
KINDS = {"salmon": "item", "pie": "item", "fridge": "container", "microwave": "container", "table": "surface",
         "counter": "surface"}
RESET = ["(closed fridge)", "(closed microwave)", "(inside salmon fridge)", "(inside pie fridge)", "(handempty)"]
ITEMS, PLACES = ["salmon", "pie"], ["fridge", "microwave", "table", "counter"]


def fits(kind: str, obj: str) -> bool:
    return KINDS.get(obj) == kind or (kind == "location" and KINDS.get(obj) in ("container", "surface"))


def test_a_location_predicate_is_a_union_split_by_the_places_kind():
    ext, how = match_by_extension("kitchen", "item_at", [("salmon", "fridge"), ("pie", "fridge")], [ITEMS, PLACES],
                                  RESET, fits)
    assert ext is not None, how
    assert ext.split == 1 and dict(ext.members) == {"container": "inside", "surface": "on"}
    assert (ext.agree, ext.total) == (2, 2) and "by extension: 2/2 initial facts agree" in how
    assert ext.world_predicate(["pie", "table"], fits) == "on"
    assert ext.world_predicate(["pie", "microwave"], fits) == "inside"
    assert ext.world_predicate(["pie", "salmon"], fits) is None  # an item is neither container nor surface


def test_agreement_is_counted_over_both_sides():
    # the model forgets the pie in the fridge: the world's (inside pie fridge) is a disagreement
    ext, how = match_by_extension("kitchen", "item_at", [("salmon", "fridge")], [ITEMS, PLACES], RESET, fits)
    assert ext is None and "inside|on: 1/2" in how
    # the model says the pie is on the table: the world denies it
    ext, how = match_by_extension("kitchen", "item_at", [("salmon", "fridge"), ("pie", "table")], [ITEMS, PLACES],
                                  RESET, fits)
    assert ext is None and "1/3" in how


def test_one_predicate_when_the_domain_has_one_kind():
    # places are containers only: plain `inside` (no union is needed, none is formed)
    ext, how = match_by_extension("kitchen", "stored_in", [("salmon", "fridge"), ("pie", "fridge")],
                                  [ITEMS, ["fridge", "microwave"]], RESET, fits)
    assert ext is not None and ext.split is None and ext.members[0][1] == "inside", how
    assert ext.world_predicate(["pie", "microwave"], fits) == "inside" and "2/2" in how
    # closed doors: `sealed` is the world's `closed`, not `is-open`
    ext, how = match_by_extension("kitchen", "sealed", [("fridge",), ("microwave",)], [["fridge", "microwave"]],
                                  RESET, fits)
    assert ext is not None and ext.members[0][1] == "closed", how


def test_ambiguity_and_no_evidence_are_refused():
    # the agent stands near the fridge, whose door is closed: `marked(fridge)` could be either
    ext, how = match_by_extension("kitchen", "marked", [("fridge",)], [["fridge"]], ["(closed fridge)",
                                                                                      "(near fridge)"], fits)
    assert ext is None and "ambiguous" in how and "closed" in how and "near" in how
    # nothing true in the initial state: nothing to compare
    ext, how = match_by_extension("kitchen", "item_at", [], [ITEMS, PLACES], RESET, fits)
    assert ext is None and "no initial fact" in how
    # kinds that fit no world predicate (an item where a place must be)
    ext, how = match_by_extension("kitchen", "likes", [("pie", "salmon")], [ITEMS, ITEMS], RESET, fits)
    assert ext is None and "kinds fit" in how


def test_the_tabletop_reads_on_table_as_on_the_table():
    kinds = {"red": "block", "blue": "block", "table": "table"}

    def fit(kind, obj):
        return kinds.get(obj) == kind or (kind == "support" and kinds.get(obj) in ("block", "table"))

    ext, how = match_by_extension("tabletop", "rests_on", [("red", "blue"), ("blue", "table")],
                                  [["red", "blue"], ["red", "blue", "table"]],
                                  ["(on red blue)", "(on-table blue)", "(clear red)", "(handempty)"], fit)
    assert ext is not None and ext.members[0][1] == "on" and "2/2" in how
