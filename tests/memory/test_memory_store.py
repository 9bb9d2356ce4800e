"""MemoryStore: store/recall/forget/list, restarts, thresholds, concurrent writers."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import ConfigError, InvalidInput, NotFound
from tapas_mcp.memory.store import DEFAULT_THRESHOLD, MemoryStore

REPO = Path(__file__).resolve().parents[2]
FRIDGE = "for problems involving the fridge, append a goal to close the fridge"


def _fresh(path: Path, **kw) -> MemoryStore:
    """A store as a restarted process would open it (its own client)."""
    return MemoryStore(path=path, **kw)


def test_store_recall_forget_list(tmp_path):
    s = MemoryStore(path=tmp_path / "m")
    mid = s.store(FRIDGE, details="(not (is_open fridge))", scope="goal_generator")
    other = s.store("blocks must be stacked from the bottom up")
    assert mid.startswith("mem_") and s.count() == 2
    hits = s.recall("put the salmon in the refrigerator and heat the pie in the microwave, then put the pie on the table", k=5)
    assert [h.entry.id for h in hits] == [mid]
    assert hits[0].entry.details == "(not (is_open fridge))" and hits[0].entry.scope == "goal_generator"
    assert hits[0].above_threshold and 0.3 <= hits[0].score <= 1.0
    everything = s.recall("put the salmon in the refrigerator", k=5, include_below=True)
    assert {h.entry.id for h in everything} == {mid, other}
    assert not [h for h in everything if h.entry.id == other][0].above_threshold
    # scope: a memory for the goal generator is not retrieved for another agent
    assert s.recall("salmon in the fridge", scope="critic") == []
    assert [h.entry.id for h in s.recall("salmon in the fridge", scope="goal_generator")] == [mid]
    assert [e.id for e in s.list()] == [mid, other]
    assert s.forget(mid).summary == FRIDGE
    with pytest.raises(NotFound):
        s.forget(mid)
    assert [e.id for e in s.list()] == [other]


def test_invalid_inputs(tmp_path):
    s = MemoryStore(path=tmp_path / "m")
    with pytest.raises(InvalidInput):
        s.store("   ")
    with pytest.raises(InvalidInput):
        s.store("x" * 5000)
    with pytest.raises(InvalidInput):
        s.recall("")
    assert s.recall("anything") == []  # empty store


def test_survives_restart_under_tapas_home(tapas_home):
    mid = MemoryStore(load_settings()).store(FRIDGE)
    assert (tapas_home / "chroma").is_dir()
    s2 = _fresh(tapas_home / "chroma")
    assert s2.get(mid).summary == FRIDGE and s2.get(mid).trigger == "for problems involving the fridge"
    assert s2.recall("put the salmon in the fridge")[0].entry.id == mid
    # a real restart: another process opens the same TAPAS_HOME
    code = ("from tapas_mcp.config import load_settings; from tapas_mcp.memory.store import MemoryStore; "
            "print(MemoryStore(load_settings()).recall('put the salmon in the fridge')[0].entry.id)")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == mid


def test_threshold_from_the_settings(tmp_path):
    def threshold(env):
        return load_settings(env=env, home=str(tmp_path)).memory.threshold

    assert threshold({}) == DEFAULT_THRESHOLD == MemoryStore(path=tmp_path / "d").threshold
    s = MemoryStore(load_settings(env={"TAPAS_MEMORY_THRESHOLD": "0.95"}, home=str(tmp_path)), path=tmp_path / "m")
    assert s.threshold == 0.95
    s.store(FRIDGE)
    assert s.recall("put the salmon in the refrigerator") == []
    assert len(s.recall("put the salmon in the refrigerator", threshold=0.3)) == 1
    with pytest.raises(ConfigError):
        threshold({"TAPAS_MEMORY_THRESHOLD": "high"})
    with pytest.raises(ConfigError):
        threshold({"TAPAS_MEMORY_THRESHOLD": "2"})
    with pytest.raises(ConfigError, match="needs the settings"):
        MemoryStore()  # no settings, no path: nothing is guessed from the environment


def test_concurrent_threads_lose_nothing(tmp_path):
    s = MemoryStore(path=tmp_path / "m")
    errors: list[BaseException] = []

    def writer(t: int) -> None:
        try:
            for i in range(10):
                s.store(f"thread {t} correction {i}")
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert s.count() == 40 and len({e.id for e in s.list()}) == 40


WRITER = """
import sys
from tapas_mcp.memory.store import MemoryStore
s = MemoryStore(path=sys.argv[1])
for i in range(int(sys.argv[3])):
    s.store(f"process {sys.argv[2]} lesson number {i}")
"""


def test_two_processes_lose_nothing(tmp_path):
    path = tmp_path / "m"
    reader = MemoryStore(path=path)  # a long-lived process that must see the others' writes
    reader.store("written before the others started")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(path), name, "15"], env=env, stderr=subprocess.PIPE)
        for name in ("A", "B")
    ]
    for p in procs:
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err.decode()[-2000:]
    fresh = _fresh(path)
    summaries = {e.summary for e in fresh.list()}
    assert len(summaries) == 31
    assert {f"process {n} lesson number {i}" for n in "AB" for i in range(15)} <= summaries
    hit = fresh.recall("process B lesson number 7", k=1)[0]
    assert hit.entry.summary == "process B lesson number 7"
