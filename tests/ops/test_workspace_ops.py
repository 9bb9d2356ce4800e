"""Workspace lifecycle at the ops level (no MCP): a rejected first submission creates no
workspace; delete_workspace empties the store of the id and removes the storyboard folder, leaves
the other workspaces alone, refuses while execute_plan runs on the workspace; gc expires idle
workspaces. Real sandbox, planners and (for the execution) a real pybullet world."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone
from pathlib import Path

import anyio
import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import Busy, Conflict, InvalidInput, NotFound, PDDLError
from tapas_mcp.ops import authoring, execution_ops, planning_ops, storyboard, workspace_ops
from tapas_mcp.ops.execution_ops import ExecutionRequest
from tapas_mcp.ops.runtime import Runtime
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM
from tests.ops.test_execution_ops import MOVES_DOMAIN, SIZES_PROBLEM
from tests.workspaces._backends import rows_naming

pytestmark = pytest.mark.anyio

DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"
UNSOLVABLE = BW_PROBLEM.replace(" (handempty))", ")")  # nothing can be picked up
PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 16


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _ids(rt) -> set[str]:
    return {w.id for w in rt.store.list(limit=1000)}


def _code(stage: str) -> str:
    return (DEMO / f"{stage}.py").read_text(encoding="utf-8")


# ------------------------------------------------------------------ rejected first submissions


async def test_rejected_first_code_submission_creates_no_workspace(rt):
    before = _ids(rt)
    for bad in ("this is not python (", "import os\nos.system('id')\n", "problem = 1\n"):
        res = await authoring.submit_stage(rt, "domain", bad)
        assert not res.accepted and res.issues, bad
        assert res.workspace is None and res.created_workspace is False
        assert "no workspace was created" in res.next_step
    with pytest.raises(InvalidInput):  # a goal before its domain: refused before anything
        await authoring.submit_stage(rt, "goal", _code("goal"))
    with pytest.raises(Conflict):  # a base version of a workspace that does not exist yet
        await authoring.submit_stage(rt, "domain", _code("domain"), base_version=1)
    assert _ids(rt) == before

    ok = await authoring.submit_stage(rt, "domain", _code("domain"), title="tower")
    assert ok.accepted and ok.created_workspace and ok.version == 1
    assert _ids(rt) == before | {ok.workspace}
    assert rt.store.get(ok.workspace).title == "tower" and rt.store.latest_build(ok.workspace).ok
    # a rejected submission to an existing workspace keeps it (and its versions)
    again = await authoring.submit_stage(rt, "domain", "problem = 1\n", workspace=ok.workspace)
    assert not again.accepted and again.workspace == ok.workspace and again.version == 1


async def test_bad_pddl_creates_no_workspace_and_good_pddl_is_stored_at_once(rt):
    before = _ids(rt)
    with pytest.raises(PDDLError):
        await planning_ops.load_pddl(rt, "(define (domain", BW_PROBLEM)
    with pytest.raises(PDDLError):
        await planning_ops.solve(rt, domain_pddl=BW_DOMAIN, problem_pddl="(define (problem")
    assert _ids(rt) == before
    loaded = await planning_ops.load_pddl(rt, BW_DOMAIN, BW_PROBLEM, title="bw")
    assert loaded.created_workspace and (loaded.domain_version, loaded.problem_version) == (1, 1)
    assert rt.store.current_versions(loaded.workspace) == {"domain_pddl": 1, "problem_pddl": 1}


async def test_inline_pddl_without_a_plan_creates_no_workspace(rt):
    before = _ids(rt)
    out = await planning_ops.solve(rt, domain_pddl=BW_DOMAIN, problem_pddl=UNSOLVABLE)
    assert out.result.status == "unsolvable" and out.workspace is None and not out.created_workspace
    assert out.plan_id is None and _ids(rt) == before
    # given a workspace, the texts and the unsolvable result are stored in it (the caller asked)
    ws = rt.store.create("keep").id
    kept = await planning_ops.solve(rt, workspace=ws, domain_pddl=BW_DOMAIN, problem_pddl=UNSOLVABLE)
    assert kept.workspace == ws and kept.plan_id is not None and rt.store.latest_plan(ws).status == "unsolvable"
    solved = await planning_ops.solve(rt, domain_pddl=BW_DOMAIN, problem_pddl=BW_PROBLEM)
    assert solved.result.status == "solved" and solved.created_workspace and solved.plan_id is not None


async def test_a_failure_after_the_workspace_was_made_removes_it(rt, monkeypatch):
    before = _ids(rt)

    def boom(*a, **kw):
        raise InvalidInput("result is too large")

    monkeypatch.setattr(rt.store, "record_plan", boom)
    with pytest.raises(InvalidInput):
        await planning_ops.solve(rt, domain_pddl=BW_DOMAIN, problem_pddl=BW_PROBLEM)
    monkeypatch.undo()
    monkeypatch.setattr(rt.store, "record_build", boom)
    with pytest.raises(InvalidInput):
        await authoring.submit_stage(rt, "domain", _code("domain"))
    monkeypatch.undo()
    assert _ids(rt) == before


# ------------------------------------------------------------------ delete_workspace


async def _full_workspace(rt) -> str:
    ws = (await authoring.submit_stage(rt, "domain", _code("domain"))).workspace
    await authoring.submit_stage(rt, "initial_state", _code("initial_state"), workspace=ws)
    await authoring.submit_stage(rt, "goal", _code("goal"), workspace=ws)
    assert (await planning_ops.solve(rt, workspace=ws)).result.status == "solved"
    rt.store.log_call(ws, "solve", {}, "ok", 0.1)
    rt.store.set_state(ws, {"agents": {"facts": {"colour": "red"}}})
    storyboard.save_storyboard(rt, ws, PNG)
    storyboard.save_storyboard(rt, ws, PNG, name="attempt-2.png")
    return ws


async def test_delete_workspace_leaves_nothing_of_it_and_keeps_the_others(rt):
    ws, other = await _full_workspace(rt), await _full_workspace(rt)
    home = Path(rt.settings.home)
    folder = home / "storyboards" / ws
    assert folder.is_dir() and any(rows_naming(rt.store, ws).values())
    other_rows = rows_naming(rt.store, other)

    out = workspace_ops.delete_workspace(rt, ws)

    assert out.deleted == ws and out.storyboard_files == 2
    assert out.removed["artifacts"] == 3 and out.removed["plans"] == 1 and out.removed["calls"] >= 1
    assert not any(rows_naming(rt.store, ws).values()), rows_naming(rt.store, ws)
    assert not folder.exists()
    assert ws not in _ids(rt) and other in _ids(rt)
    assert rows_naming(rt.store, other) == other_rows
    assert storyboard.load_storyboard(rt, other) == PNG
    for bad in (ws, "ws-aaaaaaaaaaaaaaaa", "../../etc/passwd", "", "WS-" + "A" * 16, None):
        with pytest.raises(NotFound) as exc:
            workspace_ops.delete_workspace(rt, bad)
        assert "no workspace" in exc.value.message
        assert ("it was deleted" in exc.value.message) == (bad == ws)


async def test_delete_does_not_follow_a_link_in_the_storyboard_folder(rt, tmp_path):
    ws = await _full_workspace(rt)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("mine")
    (Path(rt.settings.home) / "storyboards" / ws / "link").symlink_to(victim)
    out = workspace_ops.delete_workspace(rt, ws)
    assert out.storyboard_files == 3 and (victim / "keep.txt").read_text() == "mine"


async def test_delete_is_refused_while_an_execution_runs_on_the_workspace(rt):
    from tapas_mcp.world import WorldManager

    out = await planning_ops.solve(rt, domain_pddl=MOVES_DOMAIN, problem_pddl=SIZES_PROBLEM)
    ws = out.workspace
    started, release = anyio.Event(), anyio.Event()
    refused: list[Exception] = []

    async def hold(rec) -> None:  # after the first step: the execution is in the middle of the plan
        started.set()
        await release.wait()

    wm = WorldManager(timeout_s=60)
    try:
        async with anyio.create_task_group() as tg:
            box = {}

            async def run() -> None:
                box["res"] = await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws,
                                                                                   world="tabletop",
                                                                                   scenario="sizes",
                                                                                   use_llm=False,
                                                                                   storyboard=True), worlds=wm,
                                                                                   after_step=hold)

            tg.start_soon(run)
            with anyio.fail_after(120):
                await started.wait()
            for _ in range(2):
                try:
                    await anyio.to_thread.run_sync(workspace_ops.delete_workspace, rt, ws)
                except Busy as exc:
                    refused.append(exc)
            assert rt.store.exists(ws) and rt.store.current_versions(ws)
            release.set()
        assert len(refused) == 2 and "execute_plan" in refused[0].message
        assert box["res"].storyboard_path and Path(box["res"].storyboard_path).is_file()
        gone = workspace_ops.delete_workspace(rt, ws)  # finished: now it goes, storyboard included
        assert gone.storyboard_files >= 1 and not Path(box["res"].storyboard_path).exists()
        assert not any(rows_naming(rt.store, ws).values())
    finally:
        wm.close()


async def test_concurrent_deletes_of_one_workspace_delete_it_once(rt):
    ws = await _full_workspace(rt)
    results: list[str] = []

    async def one() -> None:
        try:
            await anyio.to_thread.run_sync(workspace_ops.delete_workspace, rt, ws)
            results.append("deleted")
        except NotFound:
            results.append("not_found")

    async with anyio.create_task_group() as tg:
        for _ in range(4):
            tg.start_soon(one)
    assert sorted(results) == ["deleted", "not_found", "not_found", "not_found"]
    assert not any(rows_naming(rt.store, ws).values())


# ------------------------------------------------------------------ gc


def test_parse_duration():
    assert workspace_ops.parse_duration("30s") == 30
    assert workspace_ops.parse_duration("15m") == 900
    assert workspace_ops.parse_duration("1d12h") == 36 * 3600
    assert workspace_ops.parse_duration(" 2W ") == 14 * 86400
    assert workspace_ops.parse_duration("0.5h") == 1800
    for bad in ("", "10", "h", "3x", "1d 2h", "-1d", "1h1", "d1"):
        with pytest.raises(InvalidInput):
            workspace_ops.parse_duration(bad)


async def test_gc_expires_idle_workspaces(rt):
    empty = rt.store.create("abandoned").id
    accepted = await _full_workspace(rt)
    leased = rt.store.create("running").id
    orphan = Path(rt.settings.home) / "storyboards" / "ws-aaaaaaaaaaaaaaaa"
    orphan.mkdir(parents=True)
    (orphan / "storyboard.png").write_bytes(PNG)
    home = rt.settings.home
    later = datetime.now(timezone.utc) + timedelta(days=8)

    # nothing is a week old yet
    assert workspace_ops.gc(rt.store, home, 7 * 86400, include_accepted=True, dry_run=True).entries == []
    dry = workspace_ops.gc(rt.store, home, 7 * 86400, dry_run=True, now=later)
    assert {e.id for e in dry.entries} >= {empty, leased} and accepted not in {e.id for e in dry.entries}
    assert {e.result for e in dry.entries} == {"would_delete"} and dry.orphan_storyboards == [orphan.name]
    assert rt.store.exists(empty) and orphan.exists()

    with rt.store.lease(leased, "execute_plan"):
        report = workspace_ops.gc(rt.store, home, 7 * 86400, now=later)
    by_id = {e.id: e for e in report.entries}
    assert by_id[empty].result == "deleted" and not rt.store.exists(empty)
    assert by_id[leased].result == "skipped" and "execute_plan" in by_id[leased].reason and rt.store.exists(leased)
    assert rt.store.exists(accepted) and not orphan.exists()

    report = workspace_ops.gc(rt.store, home, 7 * 86400, include_accepted=True, now=later)
    assert {accepted, leased} <= set(report.deleted)
    assert not (Path(home) / "storyboards" / accepted).exists()
    assert not any(rows_naming(rt.store, accepted).values())


def test_gc_collects_every_owners_workspaces_and_keeps_their_storyboards(rt):
    """gc is an administrator's run: each owner's idle workspaces go (through that owner's view), and
    a storyboard folder is an orphan only when no owner has its workspace."""
    alice = rt.for_owner("alice")
    idle, kept = alice.store.create("alice idle").id, alice.store.create("alice busy").id
    alice.store.commit(kept, "domain_pddl", BW_DOMAIN)
    storyboard.save_storyboard(alice, kept, PNG)
    later = datetime.now(timezone.utc) + timedelta(days=2)
    report = workspace_ops.gc(rt.store, rt.settings.home, 86400, now=later)
    assert idle in report.deleted and not alice.store.exists(idle)
    assert kept not in report.orphan_storyboards and storyboard.load_storyboard(alice, kept) == PNG
    with pytest.raises(NotFound) as theirs:  # the storyboard file is keyed by id, but only its owner reads it
        storyboard.load_storyboard(rt, kept)
    with pytest.raises(NotFound) as unknown:
        storyboard.load_storyboard(rt, "ws-aaaaaaaaaaaaaaab")
    assert theirs.value.message.replace(kept, "<ws>") == unknown.value.message.replace("ws-aaaaaaaaaaaaaaab", "<ws>")


def test_gc_skips_a_workspace_used_after_it_was_listed(rt, monkeypatch):
    ws = rt.store.create().id
    later = datetime.now(timezone.utc) + timedelta(days=2)
    real_idle = rt.store.idle

    def idle_then_touch(*a, **kw):
        found = real_idle(*a, **kw)
        rt.store.commit(ws, "domain_pddl", BW_DOMAIN)  # a client uses it meanwhile
        return found

    monkeypatch.setattr(rt.store, "idle", idle_then_touch)
    report = workspace_ops.gc(rt.store, rt.settings.home, 86400, now=later)
    entry = next(e for e in report.entries if e.id == ws)
    assert entry.result == "skipped" and rt.store.current_versions(ws) == {"domain_pddl": 1}


def test_gc_rejects_a_negative_age(rt):
    with pytest.raises(InvalidInput):
        workspace_ops.gc(rt.store, rt.settings.home, -1)
