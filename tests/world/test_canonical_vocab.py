"""BaseWorld.canonical spells object names with tapas_mcp.vocab.normalise (issue 23): the same answers as the
rule it replaced (``value.strip().lower()``, spaces and ``-`` to ``_``, aliases, ``fridge_305`` ids) on the
cases below, which are that rule's answers, and camelCase names now resolve too."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from tapas_mcp.world.base import BaseWorld
from tapas_mcp.world.kitchen import KitchenWorld

KINDS = {n: "item" for n in ("salmon", "pie", "fridge", "microwave", "table", "counter", "b1", "blue", "red_block")}
WORLD = SimpleNamespace(kinds=KINDS, aliases=KitchenWorld.aliases)

#: name -> what the rule before issue 23 answered
OLD_ANSWERS = {
    "fridge": "fridge", "Fridge": "fridge", " FRIDGE ": "fridge", "fridge_305": "fridge", "fridge-305": "fridge",
    "Fridge 305": "fridge", "kitchentable": "table", "kitchen_table": "table", "Kitchen Table": "table",
    "kitchen-table": "table", "KitchenTable": "table", "kitchentable_12": "table", "Refrigerator": "fridge",
    "oven": "microwave", "oven_3": "microwave", "b1": "b1", "B1": "b1", "blue": "blue", "Blue": "blue",
    "red_block": "red_block", "Red Block": "red_block", "red-block": "red_block", "salmon_1": "salmon", "pie": "pie",
    "unknown": "unknown", "blue block": "blue_block", "tile_1-1": "tile_1_1",
}


@pytest.mark.parametrize("name,before", sorted(OLD_ANSWERS.items()))
def test_the_old_answers_stand(name, before):
    assert BaseWorld.canonical(WORLD, name) == before


def test_camel_case_names_resolve_by_the_one_rule():
    assert BaseWorld.canonical(WORLD, "redBlock") == "red_block"  # before: 'redblock', no such object
    assert BaseWorld.canonical(WORLD, "kitchenTable_305") == "table" and BaseWorld.canonical(WORLD, "Fridge_7") == "fridge"
