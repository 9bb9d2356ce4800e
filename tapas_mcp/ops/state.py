"""The typed content of a workspace's state, read and written in one place.

The store keeps a workspace's state as one versioned JSON object
(:meth:`~tapas_mcp.workspaces.store.WorkspaceStore.get_state` / ``set_state`` with a base version).
:class:`StoredState` is what the layers above keep in it: the agents' short-term memory (their
events, the user's answers and the suspended conversations waiting for answers, ``agents``) and the
cached plan translations (``translations``). :func:`read_state` parses it and :func:`update_state`
is the one read-modify-write: it re-reads and re-applies the change when another writer moved the
state on, and only then gives up with ``Conflict``.

Old rows read too, and a write loses nothing it did not mean to change: a key this model does not
know is kept as it is, and so is a translation entry that does not parse (it is not offered as a
cached translation; the translation cache drops such entries when it rewrites itself:
:meth:`StoredState.set_translations`). A missing key is its default.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError

from tapas_mcp.agents.session import STATE_KEY as AGENTS_KEY
from tapas_mcp.agents.session import AgentMemory
from tapas_mcp.errors import Conflict

__all__ = ["StoredState", "TranslationEntry", "read_state", "update_state", "STATE_ATTEMPTS", "TRANSLATIONS_KEY"]

STATE_ATTEMPTS = 5
TRANSLATIONS_KEY = "translations"


class TranslationEntry(BaseModel):
    """A cached translation of one recorded plan (only LLM ones are cached)."""

    model_config = ConfigDict(extra="ignore")

    source: Literal["llm", "template"]
    digest: str = Field(description="plan_digest of the steps it translates")
    warnings: list[str] = Field(default_factory=list)
    texts: list[str] | None = Field(default=None, description="one instruction per step (source llm)")


class StoredState(BaseModel):
    """What a workspace's state holds (keys this model does not know are kept verbatim)."""

    model_config = ConfigDict(extra="allow")

    agents: AgentMemory | None = Field(default=None, description="the agents' short-term memory, with the "
                                                                  "suspended conversations (pending)")
    translations: dict[int, TranslationEntry] = Field(default_factory=dict, description="plan id -> cached translation")
    _unread: dict[str, Any] = PrivateAttr(default_factory=dict)  # translation entries that did not parse

    @classmethod
    def parse(cls, raw: Mapping[str, Any]) -> "StoredState":
        """The typed state of a stored JSON object (old rows included, see the module docstring)."""
        data = dict(raw)
        agents = data.pop(AGENTS_KEY, None)
        cache = data.pop(TRANSLATIONS_KEY, None)
        entries: dict[int, TranslationEntry] = {}
        unread: dict[str, Any] = {}
        for key, entry in (cache.items() if isinstance(cache, dict) else ()):
            try:
                entries[int(key)] = TranslationEntry.model_validate(entry)
            except (ValueError, ValidationError):
                unread[str(key)] = entry
        state = cls(agents=AgentMemory.model_validate(agents) if isinstance(agents, dict) else None,
                    translations=entries, **data)
        state._unread = unread
        return state

    def set_translations(self, entries: dict[int, TranslationEntry]) -> None:
        """Replace the whole translation cache (its entries that did not parse go too)."""
        self.translations = entries
        self._unread = {}

    def memory(self) -> AgentMemory:
        """The agents' memory (empty when none is stored)."""
        return self.agents if self.agents is not None else AgentMemory()

    def dump(self) -> dict[str, Any]:
        """The JSON object to store (absent parts are left out, as the writers before this model did)."""
        out: dict[str, Any] = dict(self.model_extra or {})
        if self.agents is not None:
            out[AGENTS_KEY] = self.agents.model_dump(mode="json")
        if self.translations or self._unread:
            out[TRANSLATIONS_KEY] = {**self._unread, **{str(k): v.model_dump(mode="json", exclude_none=True)
                                                        for k, v in self.translations.items()}}
        return out


def read_state(store: Any, ws: str) -> StoredState:
    """The workspace's typed state."""
    return StoredState.parse(store.get_state(ws).state)


def update_state(store: Any, ws: str, change: Callable[[StoredState], StoredState | None]) -> StoredState:
    """Apply ``change`` (it edits the state in place or returns a new one) under the state's version
    and return what was written: when another writer moved the state on, it is re-read and
    ``change`` applied again, up to :data:`STATE_ATTEMPTS` times, then ``Conflict`` is raised. An
    error ``change`` raises, or the store's (e.g. the state would be too large), writes nothing."""
    for _ in range(STATE_ATTEMPTS):
        st = store.get_state(ws)
        state = StoredState.parse(st.state)
        new = change(state)
        state = new if new is not None else state
        try:
            store.set_state(ws, state.dump(), base_version=st.version)
            return state
        except Conflict:
            continue
    raise Conflict(f"the state of workspace {ws} kept changing while it was written", hint="retry the call")
