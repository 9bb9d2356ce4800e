"""world.vocabulary: a model's predicate names mapped onto the worlds' (pure data, no pybullet)."""

from __future__ import annotations

import pytest

from tapas_mcp.world.vocabulary import WORLD_FACT_PREDICATES, WORLD_PREDICATES, match_predicate, world_spelling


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
