"""BaseWorld.canonical spells object names with tapas_mcp.vocab.normalise (issue 23): the same answers as the
rule it replaced on every name that rule resolved, and camelCase names now resolve too."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from tapas_mcp.world.base import BaseWorld
from tapas_mcp.world.kitchen import KitchenWorld

KINDS = {n: "item" for n in ("salmon", "pie", "fridge", "microwave", "table", "counter", "b1", "blue", "red_block")}


def _old_canonical(self, value: str) -> str:  # the rule before issue 23, kept as the oracle
    v = value.strip().lower().replace(" ", "_").replace("-", "_")
    if v in self.kinds:
        return v
    if v in self.aliases:
        return self.aliases[v]
    base, _, suffix = v.rpartition("_")
    if base and suffix.isdigit():
        base = self.aliases.get(base, base)
        if base in self.kinds:
            return base
    return v


WORLD = SimpleNamespace(kinds=KINDS, aliases=KitchenWorld.aliases)
OLD_CASES = ["fridge", "Fridge", " FRIDGE ", "fridge_305", "fridge-305", "Fridge 305", "kitchentable", "kitchen_table",
             "Kitchen Table", "kitchen-table", "KitchenTable", "kitchentable_12", "Refrigerator", "oven", "oven_3",
             "b1", "B1", "blue", "Blue", "red_block", "Red Block", "red-block", "salmon_1", "pie",
             "unknown", "blue block", "tile_1-1"]


@pytest.mark.parametrize("name", OLD_CASES)
def test_the_old_answers_stand(name):
    assert BaseWorld.canonical(WORLD, name) == _old_canonical(WORLD, name)


def test_camel_case_names_resolve_by_the_one_rule():
    assert _old_canonical(WORLD, "redBlock") == "redblock"  # before: no such object
    assert BaseWorld.canonical(WORLD, "redBlock") == "red_block"
    assert BaseWorld.canonical(WORLD, "kitchenTable_305") == "table" and BaseWorld.canonical(WORLD, "Fridge_7") == "fridge"
