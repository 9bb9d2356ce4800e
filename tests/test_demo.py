"""The README's main job: `tapas-mcp demo` over real stdio, client-authored mode (no LLM)."""

from __future__ import annotations

import io
import os

from tapas_mcp.cli.demo import run_demo


def test_demo_authors_solves_and_validates(tmp_path, monkeypatch):
    for key in list(os.environ):
        if key.startswith("TAPAS_"):
            monkeypatch.delenv(key)
    out = io.StringIO()
    assert run_demo(home=str(tmp_path / "home"), out=out) == 0
    text = out.getvalue()
    assert "generate_goal" in text and "accepted as version 1" in text
    assert "status=solved" in text and ("planner=enhsp" in text or "planner=tamer" in text)
    assert "VALID" in text and "INVALID" not in text
    assert "6. stack(green_block, red_block)" in text
