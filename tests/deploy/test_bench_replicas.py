"""`tapas-mcp bench replicas --quick`: the smoke run of the replica figures (its own deployment;
skipped like the replica tests when haproxy or PostgreSQL cannot be had, failing under CI)."""

from __future__ import annotations

import json
import os

import pytest

from tapas_bench import replicas
from tests.deploy.test_replicas import _skip_reason

pytestmark = pytest.mark.timeout(400)


def test_quick_run_measures_every_row_and_leaves_nothing(tmp_path, capsys):
    reason = _skip_reason()
    if reason and not os.environ.get("CI"):
        pytest.skip(reason)
    if not (replicas.llmp_dir() / "blocksworld").is_dir():
        pytest.skip(f"no LLM+P blocksworld under {replicas.llmp_dir()}")
    assert replicas.main(["--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "replicas.json").read_text())
    rows = [*report["replicas"].values(), report["store"]["sqlite"]]
    assert len(rows) == 4
    for fig in rows:
        for kind in ("cheap", "solve"):
            assert fig[kind]["errors"] == 0 and fig[kind]["ok"] == fig[kind]["calls"] > 0, fig[kind]
            assert 0 < fig[kind]["p50_ms"] <= fig[kind]["p95_ms"] and fig[kind]["per_s"] > 0
    assert set(report["scaling"]) == {"cheap", "solve"} and report["hardware"]["usable_cores"] >= 1
    md = (tmp_path / "replicas.md").read_text()
    assert md in capsys.readouterr().out and "usable cores" in md and "| solve | SQLite |" in md
    assert not os.path.exists(report["run_dir"])  # the bench's deployment is down
