"""Kill -9 the real HTTP server at random moments while a client commits workspace versions.

After every kill (before the restart) the SQLite store is opened directly: every version the server
confirmed is there with the same sha256, versions are contiguous, every stored text matches its stored
hash (nothing half-written), PRAGMA integrity_check is ok, and the killed server's children (sandbox
zygotes) are gone. The restarted server reports the same current version. tests/workspaces does this
for a writer process; this kills the server itself.
"""

from __future__ import annotations

import json

from tapas_bench.reliability.crash import run_crash


def test_kill9_mid_write_loses_nothing(tmp_path):
    out = run_crash(tmp_path, cycles=5, seed=7)
    print(json.dumps({k: v for k, v in out.items() if k != "per_cycle"}, indent=1))
    assert out["failures"] == [], out["failures"]
    assert out["cycles_with_zero_loss"] == 5
    # writes did land between the kills (not vacuous); how many depends on the machine's load: two helpers saw
    # only 6 on a loaded 2-core machine (the old bar was 7), so the bar is a few, not a rate
    assert out["confirmed_versions"] >= 4
    assert all(not c["orphans"] for c in out["per_cycle"])  # zygotes and the world process died with it
    assert out["world_started"] and out["world_procs_first_kill"] == 1

