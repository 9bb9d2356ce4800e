"""The README's main job: `tapas-mcp demo` over real stdio, client-authored mode (no LLM)."""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

from tapas_mcp.cli.demo import run_demo
from tapas_mcp.world.png import decode_png, png_size


def test_demo_authors_solves_validates_and_executes(tmp_path, monkeypatch):
    for key in list(os.environ):
        if key.startswith("TAPAS_"):
            monkeypatch.delenv(key)
    out = io.StringIO()
    home = tmp_path / "home"
    assert run_demo(home=str(home), out=out) == 0
    text = out.getvalue()
    assert "generate_goal" in text and "accepted as version 1" in text
    # the sizes are static bounded integers: Fast Downward on the compilation, or a numeric planner
    assert "status=solved" in text and any(f"planner={p}" in text for p in ("fast-downward", "enhsp", "tamer"))
    assert "VALID" in text and "INVALID" not in text
    assert "6. stack(green_block, red_block)" in text
    # executed in the pybullet tabletop: every step done by a skill, goal checked from geometry
    assert "execute_plan: status=success" in text and "validator verdict: success (facts)" in text
    assert "6. stack(green_block, red_block): done [stack(block=green_block, on=red_block) -> ok]" in text
    assert "missing: none" in text and "-> FAILED" not in text
    m = re.search(r"storyboard PNG \((\d+) frames\): (\S+)", text)
    assert m, text[-1500:]
    path = Path(m.group(2))
    assert path.is_file() and home in path.parents and path.name == "storyboard.png"
    png = path.read_bytes()
    w, h = png_size(png)
    assert decode_png(png).shape == (h, w, 3) and int(m.group(1)) == 8  # start + 6 steps + end
    assert "executed in the tabletop world (success)" in text


def test_storyboard_survives_a_temporary_demo_home(tmp_path, monkeypatch):
    """With no --home the demo's home is removed at the end: the storyboard is copied out first."""
    from tapas_mcp.cli import build_parser
    from tapas_mcp.cli.demo import _keep_storyboard

    src = tmp_path / "home" / "storyboards" / "ws-x" / "storyboard.png"
    src.parent.mkdir(parents=True)
    src.write_bytes(b"\x89PNG\r\n\x1a\n...")
    data = {"storyboard_path": str(src)}
    assert _keep_storyboard(data, str(tmp_path / "home"), None, temporary=False) == str(src)
    target = tmp_path / "out" / "board.png"
    assert _keep_storyboard(data, str(tmp_path / "home"), str(target), temporary=True) == str(target)
    assert target.read_bytes() == src.read_bytes()
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    first = Path(_keep_storyboard(data, "h", None, temporary=True))
    second = Path(_keep_storyboard(data, "h", None, temporary=True))
    assert first.parent == tmp_path / "tmp" and first.name.startswith("tapas-demo-storyboard-")
    assert first != second and first.read_bytes() == second.read_bytes() == src.read_bytes()
    assert _keep_storyboard({"storyboard_path": None}, "h", None, temporary=True) is None
    assert build_parser().parse_args(["demo", "--storyboard", "x.png"]).storyboard == "x.png"


def test_storyboard_is_never_written_through_a_symbolic_link(tmp_path, monkeypatch):
    """A link planted in the temp directory (the old fixed name) or given as --storyboard is not followed."""
    import pytest

    from tapas_mcp.cli.demo import DemoFailed, _keep_storyboard

    src = tmp_path / "home" / "storyboard.png"
    src.parent.mkdir()
    src.write_bytes(b"\x89PNG\r\n\x1a\nboard")
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    shared_tmp = tmp_path / "tmp"
    shared_tmp.mkdir()
    (shared_tmp / "tapas-demo-storyboard.png").symlink_to(victim)
    monkeypatch.setattr("tempfile.tempdir", str(shared_tmp))
    out = Path(_keep_storyboard({"storyboard_path": str(src)}, "h", None, temporary=True))
    assert not out.is_symlink() and out.read_bytes() == src.read_bytes()
    link = tmp_path / "board.png"
    link.symlink_to(victim)
    with pytest.raises(DemoFailed, match="symbolic link"):
        _keep_storyboard({"storyboard_path": str(src)}, "h", str(link), temporary=True)
    assert victim.read_text() == "precious" and link.is_symlink()
    regular = tmp_path / "board2.png"
    regular.write_text("old")
    assert _keep_storyboard({"storyboard_path": str(src)}, "h", str(regular), temporary=True) == str(regular)
    assert regular.read_bytes() == src.read_bytes()
    assert [p.name for p in tmp_path.glob(".tapas-storyboard-*")] == []


def test_llm_mode_world_names_map_onto_the_model(tmp_path):
    """LLM mode names its objects itself; the demo's world then names blocks by colour. The executor
    and validator map the model's names (here the demo's blue_block, ...) onto them."""
    import anyio

    from tapas_mcp.cli.demo import DEMO_DIR, LLM_BLOCKS
    from tapas_mcp.config import load_settings
    from tapas_mcp.ops import execution_ops, planning_ops
    from tapas_mcp.ops.execution_ops import ExecutionRequest
    from tapas_mcp.ops.runtime import Runtime
    from tapas_mcp.world import WorldManager

    async def run():
        rt = Runtime.open(load_settings(env={}, home=str(tmp_path / "home"), sandbox_workers=1))
        wm = WorldManager(timeout_s=60, quiet=True)
        try:
            ws = rt.store.create("llm-mode names").id
            for stage in ("domain", "initial_state", "goal"):
                rt.store.commit(ws, stage, (DEMO_DIR / f"{stage}.py").read_text(encoding="utf-8"), author="client")
            await planning_ops.solve(rt, workspace=ws)
            return await execution_ops.execute_plan(rt, ExecutionRequest(workspace=ws, world="tabletop",
                                                                         scenario="custom",
                                                                         options={"blocks": LLM_BLOCKS},
                                                                         use_llm=False), worlds=wm)
        finally:
            wm.close()
            rt.close()

    res = anyio.run(run)
    assert res.status == "success" and res.metrics.skills_failed == 0
    assert res.steps[0].calls[0].args == {"block": "green", "below": "blue"}
    assert {a.world_atom for a in res.goal.atoms} == {"(on-table blue)", "(on red blue)", "(on green red)"}
