"""Typed persistence: the workspace state (ops.state) and recorded plans (PlanRecord.result) read
and written typed, old rows included, and the one read-modify-write with its retry."""

from __future__ import annotations

import pytest

from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.errors import Conflict, InvalidInput
from tapas_mcp.ops.state import STATE_ATTEMPTS, StoredState, TranslationEntry, read_state, update_state
from tapas_mcp.results import SolveResult
from tapas_mcp.workspaces import WorkspaceStore


@pytest.fixture
def store(tmp_path):
    s = WorkspaceStore(tmp_path / "ws.db")
    yield s
    s.close()


OLD_STATE = {  # a row written the old way: plain dicts, string plan ids, a key no model knows
    "agents": {"descriptions": {"goal": "stack the blocks"}, "facts": {"q1": "red"}, "events": ["asked q1"],
               "retired_field": 1},
    "translations": {"7": {"source": "llm", "digest": "abc", "warnings": [], "texts": ["pick a"]},
                     "8": {"source": "telepathy"}, "x": {"source": "llm", "digest": "d"}},
    "pending_questions": ["which table?"],
}


def test_an_old_state_row_reads_typed_and_keeps_what_it_does_not_know(store):
    ws = store.create().id
    store.set_state(ws, OLD_STATE)
    st = read_state(store, ws)
    assert st.memory().descriptions == {"goal": "stack the blocks"} and st.memory().facts == {"q1": "red"}
    assert st.translations == {7: TranslationEntry(source="llm", digest="abc", texts=["pick a"])}  # bad ones unread
    assert st.model_extra == {"pending_questions": ["which table?"]}

    update_state(store, ws, lambda s: s.memory().event("resumed"))  # an edit that changes nothing typed
    raw = store.get_state(ws).state
    assert raw["pending_questions"] == ["which table?"]  # another layer's key survives the typed write
    assert raw["translations"] == {"7": {"source": "llm", "digest": "abc", "warnings": [], "texts": ["pick a"]},
                                   "8": {"source": "telepathy"}, "x": {"source": "llm", "digest": "d"}}  # kept
    assert raw["agents"]["facts"] == {"q1": "red"}


def test_the_translation_cache_drops_unreadable_entries_when_it_rewrites_itself(store):
    ws = store.create().id
    store.set_state(ws, OLD_STATE)
    fresh = TranslationEntry(source="llm", digest="new", texts=["x"])
    update_state(store, ws, lambda s: s.set_translations({**s.translations, 9: fresh}))
    assert set(store.get_state(ws).state["translations"]) == {"7", "9"}


def test_an_empty_state_writes_nothing_it_does_not_hold(store):
    ws = store.create().id
    assert read_state(store, ws) == StoredState()

    def remember(s: StoredState) -> None:
        s.agents = AgentMemory(descriptions={"domain": "blocks"})

    update_state(store, ws, remember)
    assert set(store.get_state(ws).state) == {"agents"}  # no empty translations key


class _Racing:
    """A store whose every set_state first lets another writer in (``races`` times)."""

    def __init__(self, store, races: int) -> None:
        self.store, self.races, self.calls = store, races, 0

    def get_state(self, ws):
        return self.store.get_state(ws)

    def set_state(self, ws, state, base_version=None):
        if self.races:
            self.races -= 1
            cur = self.store.get_state(ws)
            self.store.set_state(ws, {**cur.state, "other": self.races})
        self.calls += 1
        return self.store.set_state(ws, state, base_version=base_version)


def test_update_state_reapplies_on_a_stale_base_and_keeps_the_other_writer(store):
    ws = store.create().id
    seen: list[dict] = []

    def change(s: StoredState) -> None:
        seen.append(dict(s.model_extra or {}))
        s.translations[3] = TranslationEntry(source="llm", digest="d", texts=["t"])

    racing = _Racing(store, races=2)
    written = update_state(racing, ws, change)
    assert seen == [{}, {"other": 1}, {"other": 0}]  # re-read and re-applied after each lost race
    assert written.translations[3].digest == "d"
    assert store.get_state(ws).state == {"other": 0, "translations": {"3": {"source": "llm", "digest": "d",
                                                                             "warnings": [], "texts": ["t"]}}}


def test_update_state_gives_up_with_conflict_and_writes_nothing_of_its_own(store):
    ws = store.create().id
    racing = _Racing(store, races=STATE_ATTEMPTS)
    with pytest.raises(Conflict, match="kept changing"):
        update_state(racing, ws, lambda s: setattr(s, "agents", AgentMemory(events=["mine"])))
    assert "agents" not in store.get_state(ws).state


def test_an_error_in_the_change_writes_nothing(store):
    ws = store.create().id
    store.set_state(ws, {"agents": {"events": ["kept"]}})
    before = store.get_state(ws).version

    def refuse(s: StoredState) -> None:
        s.agents = AgentMemory()
        raise InvalidInput("already being answered")

    with pytest.raises(InvalidInput):
        update_state(store, ws, refuse)
    assert store.get_state(ws).version == before and store.get_state(ws).state["agents"]["events"] == ["kept"]


def test_recorded_plans_read_as_solve_results_old_rows_included(store):
    ws = store.create().id
    store.commit(ws, "domain_pddl", "(define (domain d))")
    new = SolveResult(status="solved", planner="fast-downward", length=0)
    store.record_plan(ws, new, origin="pddl")
    store.record_plan(ws, {"status": "solved", "plan": [{"index": 0, "action": "pick", "args": ["a"]}],
                           "length": 1, "planner_log": "a field of an older version"}, origin="pddl")
    store.record_plan(ws, {"plan": []}, origin="pddl")  # no status at all
    odd, old, fresh = store.plans(ws, limit=3)
    assert isinstance(fresh.result, SolveResult) and fresh.result == new
    assert old.result.status == "solved" and old.result.plan[0].text() == "pick(a)"  # the unknown key dropped
    assert odd.result.status == "error" and "old plan record" in odd.result.message
    assert odd.status is None  # the row's own column is what it was
