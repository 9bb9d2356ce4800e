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
    assert "status=solved" in text and ("planner=enhsp" in text or "planner=tamer" in text)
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


def test_demo_in_a_temp_home_keeps_the_storyboard(tmp_path, monkeypatch):
    for key in list(os.environ):
        if key.startswith("TAPAS_"):
            monkeypatch.delenv(key)
    out = io.StringIO()
    target = tmp_path / "out" / "board.png"
    assert run_demo(out=out, storyboard=str(target)) == 0
    assert f"storyboard PNG (8 frames): {target}" in out.getvalue()
    assert target.read_bytes().startswith(b"\x89PNG")
