"""tapas_mcp.vocab: the one name rule (tokens, normalise) and the behaviours its callers relied on
when each had a tokenizer / normaliser of its own (mapping, world vocabulary, executor, replan)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from tapas_mcp import vocab
from tapas_mcp.agents.execution import WorldView, match_object
from tapas_mcp.ops.replan import world_atom
from tapas_mcp.planning.mapping.info import GroundTruthInfo
from tapas_mcp.planning.mapping.names import gt_action_candidates, object_map, words
from tapas_mcp.planning.mapping.predicates import canonical_predicate, match_predicate, predicate_tokens
from tapas_mcp.vocab import normalise, tokens
from tapas_mcp.world.models import SkillInfo


@pytest.mark.parametrize("name,expected", [
    ("putBlockOnto", ["put", "block", "onto"]), ("put-block_onto", ["put", "block", "onto"]),
    ("Put Block  Onto", ["put", "block", "onto"]), ("block1Top", ["block1", "top"]),
    ("tile_1-1", ["tile", "1", "1"]), ("fridge_305", ["fridge", "305"]), ("robot1_left", ["robot1", "left"]),
    ("?x", ["x"]), ("-", []), ("", []), ("ontable", ["ontable"]),
])
def test_tokens_split_camel_case_separators_and_keep_digits_with_their_word(name, expected):
    assert tokens(name) == expected


def test_normalise_is_one_key_for_every_spelling():
    spellings = ["onTable", "on-table", "on_table", "OnTable", "ontable", " On Table "]
    assert {normalise(s) for s in spellings} == {"ontable"}
    assert normalise("Pick_Up") == normalise("pick-up") == normalise("pickup") == normalise("pickUp")
    assert normalise("On_Table", "-") == "on-table" and normalise("onTable", "_") == "on_table"
    # with a separator, word boundaries stay: two different objects never collapse
    assert normalise("tile_1-1", "_") != normalise("tile_11", "_") and normalise("tile_1-1") == normalise("tile_11")


def test_vocab_is_a_bottom_layer_module_of_the_stdlib_only():
    tree = ast.parse(Path(vocab.__file__).read_text(encoding="utf-8"))
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported - {"__future__"} <= set(sys.stdlib_module_names), imported


# --------------------------------------------------------------------------- the callers' behaviours
def test_world_spelling_of_predicates_on_table_and_friends():
    assert {canonical_predicate(s) for s in ("onTable", "on-table", "on_table", "ontable", "On_Table")} == {"on-table"}
    assert canonical_predicate("hand_empty") == canonical_predicate("armEmpty") == "handempty"
    assert canonical_predicate("door_is_open") == "door-is-open"  # unknown to the worlds: the '-' spelling
    assert world_atom("(onTable A)") == world_atom("(on_table  a)") == "(on-table a)"


def test_item_at_reads_as_item_near_by_tokens_and_is_left_to_the_extension_match():
    # `at` is the world's `near` by token synonym, `item` a kind: by tokens item_at would be near(x)...
    assert predicate_tokens("item_at") == ["item", "near"] == predicate_tokens("itemAt")
    # ...but near takes one argument: a two-place item_at has no name match (extension decides, see
    # tests/world/test_kitchen_item_at.py), while on_surface/onSurface map by name tokens
    assert match_predicate("kitchen", "item_at", 2)[0] is None
    assert match_predicate("kitchen", "onSurface", 2)[0] == match_predicate("kitchen", "on_surface", 2)[0] == "on"


def test_mapping_names_digits_stay_apart_and_words_drop_stop_words():
    gt = GroundTruthInfo(actions={"pick-up": [["tile"]], "put-down": [["tile"]]},
                         objects={"tile_1-1": "tile", "tile_11": "tile", "robot1-left": "tile"},
                         parents={"tile": None})
    got, missing = object_map({"TILE_1-1", "tile-1-1", "tile_11", "robot1Left", "tile111"}, gt)
    assert got == {"TILE_1-1": "tile_1-1", "tile-1-1": "tile_1-1", "tile_11": "tile_11", "robot1Left": "robot1-left"}
    assert missing == ["tile111"]
    assert [g for g, how, _ in gt_action_candidates("pickUp", gt) if how == "exact"] == ["pick-up"]
    assert words("put_wheel_on_hub") == words("putWheelOnHub") == {"put", "wheel", "hub"}
    assert words("fillShotGlasses") == {"fill", "shot", "glasse"}


def test_executor_objects_and_skills_by_the_same_rule():
    names = ["blue", "red", "table", "fridge"]
    for arg in ("Blue_Block", "block-blue", "blueBlock", "Blue Block"):
        assert match_object(arg, names) == "blue", arg
    assert match_object("fridge_305", names) == "fridge" and match_object("kitchentable", names) == "table"
    assert match_object("h0", names) is None
    view = WorldView(world="kitchen", skills=[SkillInfo(name="switch_on", world="kitchen", description="", parameters=[])])
    assert view.skill("switch-on") is view.skill("switchOn") is view.skill("switch_on") is not None
    assert view.skill("switch") is None
