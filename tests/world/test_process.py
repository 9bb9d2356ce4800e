"""World processes: crash and hang give clean errors and recover; nothing reaches the parent's fd 1."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tapas_mcp.world import WorldError, WorldManager

REPO = Path(__file__).resolve().parents[2]


def test_crash_gives_clean_error_and_recovers():
    with WorldManager(debug_ops=True, quiet=True, timeout_s=30) as m:
        m.reset("tabletop", "sizes", 2)
        res, _ = m.execute("tabletop", "pick", ["green"])
        assert res.success
        with pytest.raises(WorldError) as ei:
            m.request("tabletop", "_crash")
        assert ei.value.code == "world_crashed"
        state, _ = m.state("tabletop")  # restarted in the last scenario and seed
        assert state.restarted and state.scenario == "sizes" and state.seed == 2
        assert "(handempty)" in state.facts
        res, _ = m.execute("tabletop", "pick", ["green"])
        assert res.success


def test_hang_times_out_and_recovers():
    with WorldManager(debug_ops=True, quiet=True, timeout_s=30) as m:
        m.facts("kitchen")
        with pytest.raises(WorldError) as ei:
            m.request("kitchen", "_hang", timeout_s=1.0)
        assert ei.value.code == "world_timeout"
        assert "(handempty)" in m.facts("kitchen")


def test_bad_scenario_and_world(wm):
    with pytest.raises(WorldError) as ei:
        wm.reset("tabletop", "moon", 0)
    assert ei.value.code == "bad_args"
    from tapas_mcp.errors import InvalidInput

    with pytest.raises(InvalidInput):
        wm.facts("garage")


def test_list_skills(wm):
    skills, scenarios = wm.list_skills("kitchen")
    names = {s.name for s in skills}
    assert {"walk_to", "open", "close", "grab", "put_in", "put_on", "switch_on", "switch_off", "wait"} <= names
    assert "default" in scenarios
    skills, _ = wm.list_skills("tabletop")
    pick = next(s for s in skills if s.name == "pick")
    assert pick.parameters[0].type == "block" and pick.preconditions and pick.description


def test_render_png(wm):
    png = wm.render_png("tabletop")
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 2000


CHILD = """
import sys
from tapas_mcp.world import WorldManager
with WorldManager(quiet=False) as m:
    m.reset("tabletop", "three_blocks", 0)
    r, png = m.execute("tabletop", "pick", ["red"], image=True)
    assert r.success and png
    m.facts("kitchen")
sys.stderr.write("done\\n")
"""


def test_nothing_printed_to_parent_stdout():
    proc = subprocess.run([sys.executable, "-c", CHILD], cwd=REPO, capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    assert proc.stdout == b""
    assert b"done" in proc.stderr


def test_camera_views(wm):
    for world, view in (("tabletop", "top"), ("tabletop", "front"), ("kitchen", "agent"), ("kitchen", "top")):
        png = wm.render_png(world, view=view)
        assert png.startswith(b"\x89PNG")


def test_server_side_import_does_not_load_pybullet():
    code = "import sys, tapas_mcp.world, tapas_mcp.server.tools_world; assert 'pybullet' not in sys.modules"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr.decode()[-1000:]
