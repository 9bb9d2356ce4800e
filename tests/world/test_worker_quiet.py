"""The world process keeps stderr clean: pybullet's import banner is dropped, everything else passes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tapas_mcp.world import worker


@pytest.mark.parametrize("world", ["tabletop", "kitchen"])
def test_world_process_prints_no_pybullet_banner(world, tmp_path):
    out = subprocess.run([sys.executable, "-m", "tapas_mcp.world.worker", world], input='{"id": 1, "op": "ping"}\n',
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path))
    assert out.returncode == 0, out.stderr
    replies = [json.loads(line) for line in out.stdout.splitlines()]
    assert replies[0]["result"]["ready"] == world and replies[1]["result"]["pong"] is True
    assert "pybullet build time" not in out.stderr


def test_import_drops_only_the_banner(tmp_path, monkeypatch, capfd):
    (tmp_path / "noisy_world_module.py").write_text(
        "import os\nos.write(2, b'pybullet build time: Jan 29 2025 23:17:20\\nreal warning from C\\n')\nVALUE = 7\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert worker._import_world("noisy_world_module").VALUE == 7
    err = capfd.readouterr().err
    assert "pybullet build time" not in err and "real warning from C" in err
