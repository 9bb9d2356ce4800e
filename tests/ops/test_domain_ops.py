"""Shared domains at the ops level (no MCP, no LLM): client-written code in real sandboxes and
planners. Publish from A; B starts from it; B's accepted change becomes version 2 (auto) after A's
plan is re-validated; C starts at version 2; a change that breaks A's plan is rejected naming A;
two concurrent changes on version 1 end with one version 2; bad refs, `off`, `propose` + accept."""

from __future__ import annotations

import dataclasses

import anyio
import pytest

from tapas_mcp.config import load_settings
from tapas_mcp.errors import Conflict, InvalidInput, NotFound
from tapas_mcp.ops import authoring, domain_ops, planning_ops
from tapas_mcp.ops.runtime import Runtime
from tests.server.test_tools import BW_DOMAIN, BW_PROBLEM

pytestmark = pytest.mark.anyio

DOMAIN = """from unified_planning.shortcuts import *
Room = UserType("Room")
at = Fluent("at", BoolType(), r=Room)
connected = Fluent("connected", BoolType(), a=Room, b=Room)
move = InstantaneousAction("move", a=Room, b=Room)
a, b = move.parameters
move.add_precondition(at(a))
move.add_precondition(connected(a, b))
move.add_effect(at(a), False)
move.add_effect(at(b), True)
problem = Problem("rooms")
problem.add_fluent(at, default_initial_value=False)
problem.add_fluent(connected, default_initial_value=False)
problem.add_action(move)
"""
#: keeps every plan valid (a new fluent the move sets)
VISITED = DOMAIN.replace('move.add_effect(at(b), True)\n', 'move.add_effect(at(b), True)\nmove.add_effect(visited(b), True)\n') \
    .replace('move = Inst', 'visited = Fluent("visited", BoolType(), r=Room)\nmove = Inst') \
    .replace('problem.add_action(move)', 'problem.add_fluent(visited, default_initial_value=False)\nproblem.add_action(move)')
#: (on top of VISITED) the way back must be connected too: A (one-way corridors) has no plan any more
BOTH_WAYS = VISITED.replace("move.add_precondition(connected(a, b))\n",
                            "move.add_precondition(connected(a, b))\nmove.add_precondition(connected(b, a))\n")
#: the action renamed: a stored plan fails, a new one is found
RENAMED = DOMAIN.replace('InstantaneousAction("move"', 'InstantaneousAction("go"')

ONE_WAY = """r1, r2, r3 = Object("r1", Room), Object("r2", Room), Object("r3", Room)
problem.add_objects([r1, r2, r3])
problem.set_initial_value(at(r1), True)
problem.set_initial_value(connected(r1, r2), True)
problem.set_initial_value(connected(r2, r3), True)
"""
TWO_WAY = ONE_WAY + """problem.set_initial_value(connected(r2, r1), True)
problem.set_initial_value(connected(r3, r2), True)
"""
GOAL = "problem.add_goal(at(r3))\n"


@pytest.fixture()
def anyio_backend():
    return "asyncio"


@pytest.fixture(scope="module")
def base_rt(tmp_path_factory):
    runtime = Runtime.open(load_settings(env={}, home=str(tmp_path_factory.mktemp("domains") / "home"),
                                         sandbox_workers=1))
    try:
        yield runtime
    finally:
        runtime.close()


def with_policy(rt: Runtime, policy: str) -> Runtime:
    return dataclasses.replace(rt, settings=rt.settings.with_(domain_updates=policy))


async def _solved_a(rt: Runtime, name: str, init: str = ONE_WAY) -> str:
    """Workspace A: the rooms domain, its own problem, a solved plan; published as ``name``."""
    a = (await authoring.submit_stage(rt, "domain", DOMAIN)).workspace
    await authoring.submit_stage(rt, "initial_state", init, workspace=a)
    await authoring.submit_stage(rt, "goal", GOAL, workspace=a)
    assert (await planning_ops.solve(rt, workspace=a)).result.status == "solved"
    pub = domain_ops.publish_domain(rt, a, name, reason="rooms and corridors")
    assert (pub.name, pub.outcome, pub.version) == (name, "published", 1) and a in pub.message
    assert rt.store.domain_version(name).kind == "domain" and rt.store.domain_link(a).version == 1
    return a


async def _start(rt: Runtime, ref: str, init: str = TWO_WAY) -> str:
    res = await authoring.submit_stage(rt, "initial_state", init, domain_ref=ref)
    assert res.accepted and res.created_workspace, res.issues
    await authoring.submit_stage(rt, "goal", GOAL, workspace=res.workspace)
    return res.workspace


async def test_a_fix_in_b_becomes_version_2_checked_against_a_and_c_starts_from_it(base_rt):
    rt = with_policy(base_rt, "auto")
    a = await _solved_a(rt, "rooms")
    b = await _start(rt, "rooms")
    assert rt.store.artifact(b, "domain").text == DOMAIN
    assert rt.store.domain_link(b).model_dump() == {"name": "rooms", "started_version": 1, "version": 1}

    res = await authoring.submit_stage(rt, "domain", VISITED, workspace=b, reason="record visited rooms")
    assert res.accepted and res.version == 2
    upd = res.shared_domain
    assert (upd.name, upd.outcome, upd.version, upd.base_version) == ("rooms", "applied", 2, 1)
    assert [(c.workspace, c.outcome) for c in upd.checked] == [(a, "valid")]  # A's stored plan, re-validated
    assert "1 plan(s) re-validated" in upd.message and upd.review == "skipped: no LLM is configured"
    v2 = rt.store.domain_version("rooms")
    assert (v2.version, v2.origin_workspace, v2.reason, v2.status) == (2, b, "record visited rooms", "accepted")
    assert "+visited = Fluent" in v2.diff and v2.checks["plans"][0]["workspace"] == a
    assert rt.store.domain_link(b).version == 2 and rt.store.domain_link(a).version == 1

    c = await _start(rt, "rooms")
    assert rt.store.artifact(c, "domain").text == VISITED
    assert rt.store.domain_link(c).started_version == 2

    # a change that leaves A without a plan is rejected, naming A; the head stays at 2
    broken = await authoring.submit_stage(rt, "domain", BOTH_WAYS, workspace=c)
    assert broken.accepted  # the change stands in C itself
    upd = broken.shared_domain
    assert upd.outcome == "rejected" and upd.version == 3 and a in upd.message
    assert next(ch for ch in upd.checked if ch.workspace == a).outcome == "breaks"
    assert rt.store.domain_version("rooms").version == 2
    v3 = rt.store.domain_version("rooms", 3)
    assert v3.status == "rejected" and a in v3.status_reason and v3.origin_workspace == c

    # a change that breaks A's stored plan but not A's task: A is re-solved and the change applied
    d = await _start(rt, "rooms")
    renamed = await authoring.submit_stage(rt, "domain", VISITED.replace('InstantaneousAction("move"',
                                                                         'InstantaneousAction("go"'), workspace=d)
    upd = renamed.shared_domain
    assert (upd.outcome, upd.version) == ("applied", 4)
    assert {ch.workspace: ch.outcome for ch in upd.checked}[a] == "re_solved"


async def test_two_concurrent_changes_on_version_1_make_one_version_2(base_rt):
    rt = with_policy(base_rt, "auto")
    a = await _solved_a(rt, "race")
    b1, b2 = await _start(rt, "race"), await _start(rt, "race")
    results = {}

    async def change(ws: str, code: str) -> None:
        results[ws] = (await authoring.submit_stage(rt, "domain", code, workspace=ws)).shared_domain

    async with anyio.create_task_group() as tg:
        tg.start_soon(change, b1, VISITED)
        tg.start_soon(change, b2, RENAMED)
    outcomes = sorted(u.outcome for u in results.values())
    assert outcomes == ["applied", "conflict"], results
    won = next(ws for ws, u in results.items() if u.outcome == "applied")
    lost = next(u for u in results.values() if u.outcome == "conflict")
    assert lost.version == 2 and won in lost.message  # names the winner
    assert [(v.version, v.origin_workspace) for v in rt.store.domain_versions("race")] == [(1, a), (2, won)]


async def test_propose_lists_the_change_until_the_client_accepts_it(base_rt):
    rt = with_policy(base_rt, "propose")
    a = await _solved_a(rt, "prop")
    b = await _start(rt, "prop")
    upd = (await authoring.submit_stage(rt, "domain", VISITED, workspace=b)).shared_domain
    assert (upd.outcome, upd.version) == ("proposed", 2) and "accept_domain_update" in upd.message
    assert rt.store.domain_version("prop").version == 1 and rt.store.domain_link(b).version == 1
    with pytest.raises(NotFound, match="accepted"):  # a proposal is no ref to start from
        domain_ops.resolve(rt, "prop@2")
    done = await domain_ops.accept_domain_update(rt, "prop", 2)
    assert done.outcome == "applied" and [(c.workspace, c.outcome) for c in done.checked] == [(a, "valid")]
    assert rt.store.domain_version("prop").version == 2 and rt.store.domain_link(b).version == 2
    with pytest.raises(Conflict, match="accepted, not proposed"):
        await domain_ops.accept_domain_update(rt, "prop", 2)
    # a second proposal, rejected by the client
    upd = (await authoring.submit_stage(rt, "domain", VISITED + "# tidy\n", workspace=b)).shared_domain
    assert (upd.outcome, upd.version, upd.base_version) == ("proposed", 3, 2)
    out = domain_ops.reject_domain_update(rt, "prop", 3, "not needed")
    assert out.outcome == "rejected" and rt.store.domain_version("prop", 3).status_reason == "not needed"


async def test_off_keeps_the_change_in_the_workspace(base_rt):
    rt = with_policy(base_rt, "off")
    await _solved_a(rt, "quiet")
    b = await _start(rt, "quiet")
    upd = (await authoring.submit_stage(rt, "domain", VISITED, workspace=b)).shared_domain
    assert upd.outcome == "off" and "TAPAS_DOMAIN_UPDATES=off" in upd.message
    assert [v.version for v in rt.store.domain_versions("quiet")] == [1]
    # a workspace that did not start from a shared domain reports nothing
    plain = (await authoring.submit_stage(rt, "domain", DOMAIN)).workspace
    assert (await authoring.submit_stage(rt, "domain", VISITED, workspace=plain)).shared_domain is None


async def test_bad_refs_are_structured_errors_that_create_nothing(base_rt):
    rt = base_rt
    await _solved_a(rt, "known")
    before = rt.store.count()
    with pytest.raises(NotFound) as exc:
        await authoring.submit_stage(rt, "initial_state", ONE_WAY, domain_ref="unknown")
    assert "known" in exc.value.details["known_names"]
    with pytest.raises(NotFound, match="no version 7") as exc:
        await authoring.submit_stage(rt, "initial_state", ONE_WAY, domain_ref="known@7")
    assert exc.value.details["versions"] == [1]
    for bad in ("Known", "known@0", "known@x", "a b", "", "known@1@2"):
        with pytest.raises(InvalidInput, match="malformed domain_ref"):
            await authoring.submit_stage(rt, "initial_state", ONE_WAY, domain_ref=bad)
    ws = (await authoring.submit_stage(rt, "domain", DOMAIN)).workspace
    before = rt.store.count()
    with pytest.raises(InvalidInput, match="omit `workspace`"):
        await authoring.submit_stage(rt, "initial_state", ONE_WAY, workspace=ws, domain_ref="known")
    with pytest.raises(InvalidInput, match="not a domain"):
        await authoring.submit_stage(rt, "domain", DOMAIN, domain_ref="known")
    with pytest.raises(InvalidInput, match="is domain, not domain pddl"):
        await planning_ops.load_pddl(rt, None, BW_PROBLEM, domain_ref="known")
    # an initial state that does not fit the shared domain: no workspace is left behind
    rejected = await authoring.submit_stage(rt, "initial_state", "problem.add_object(Object('x', Nope))\n",
                                            domain_ref="known")
    assert not rejected.accepted and rejected.workspace is None
    assert rt.store.count() == before
    with pytest.raises(Conflict, match="exists"):
        domain_ops.publish_domain(rt, ws, "known")


async def test_a_pddl_domain_is_shared_through_load_pddl_and_solve(base_rt):
    rt = with_policy(base_rt, "auto")
    a = (await planning_ops.solve(rt, domain_pddl=BW_DOMAIN, problem_pddl=BW_PROBLEM)).workspace
    assert domain_ops.publish_domain(rt, a, "bw").version == 1 and rt.store.domain_version("bw").kind == "domain_pddl"
    loaded = await planning_ops.load_pddl(rt, None, BW_PROBLEM, domain_ref="bw")
    assert rt.store.artifact(loaded.workspace, "domain_pddl").text == BW_DOMAIN
    assert rt.store.domain_link(loaded.workspace).name == "bw"
    out = await planning_ops.solve(rt, problem_pddl=BW_PROBLEM, domain_ref="bw@1")
    assert out.result.status == "solved" and rt.store.domain_link(out.workspace).started_version == 1
    # a PDDL change in a workspace on it is checked against A's plan and applied
    changed = BW_DOMAIN.replace("(:requirements :strips)", "(:requirements :strips) ; commented")
    res = await planning_ops.load_pddl(rt, changed, BW_PROBLEM, workspace=loaded.workspace)
    assert res.shared_domain.outcome == "applied" and res.shared_domain.version == 2
    assert {c.workspace: c.outcome for c in res.shared_domain.checked}[a] == "valid"
    with pytest.raises(InvalidInput, match="is domain pddl, not domain"):
        await authoring.submit_stage(rt, "initial_state", "x = 1\n", domain_ref="bw")
