"""kill -9 during writes: the store survives (no lost or half-written version), and a world process
ends with the server."""

from __future__ import annotations

import hashlib
import json
import random
import sqlite3
import threading
import time
from pathlib import Path

from tapas_bench.reliability.load import pct_or_none
from tapas_bench.reliability.server import (
    RawSession,
    ServerProc,
    bw_domain,
    cmdline,
    descendants,
    structured,
    wait_gone,
)


def _db_rows(db: Path, ws: str) -> tuple[list[tuple[int, str, str]], str]:
    conn = sqlite3.connect(db, timeout=30)
    try:
        rows = conn.execute("SELECT version, sha256, text FROM artifacts WHERE workspace_id = ? AND kind = 'domain' "
                            "ORDER BY version", (ws,)).fetchall()
        check = conn.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        conn.close()
    return rows, check


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_crash(workdir: Path, *, cycles: int = 6, seed: int = 1, max_kill_after_s: float = 1.5) -> dict:
    """Kill -9 the HTTP server at random moments while a client commits domain versions; after each
    kill check the store (every confirmed version intact, versions contiguous, nothing half-written,
    integrity_check ok), check the server's processes went with it, restart and continue."""
    rng = random.Random(seed)
    home = Path(workdir) / "home"
    confirmed: dict[int, str] = {}
    per_cycle: list[dict] = []
    failures: list[str] = []
    ws: str | None = None
    restart_s: list[float] = []
    srv = ServerProc(home)
    t0 = time.perf_counter()
    srv.start()
    restart_s.append(time.perf_counter() - t0)
    try:
        s = RawSession(srv.port)
        s.open()
        ws = structured(s.tool("generate_domain", {"code": bw_domain()}))["workspace"]
        confirmed[1] = _sha(bw_domain())
        # a world process (pybullet) too: the first kill must not orphan it either
        world_started = not s.tool("reset_world", {"world": "tabletop"}, timeout=120).get("isError")
        world_procs = sum("world" in cmdline(p) for p in descendants(srv.pid))
        for cycle in range(cycles):
            stop = threading.Event()
            sent = [0]
            errors_seen: list[str] = []

            def writer(port: int = srv.port, stop=stop, sent=sent, errors_seen=errors_seen, cycle=cycle) -> None:
                sess = RawSession(port)
                try:
                    sess.open()
                except Exception as exc:  # noqa: BLE001 - the kill may come early
                    errors_seen.append(f"open: {exc!r}")
                    return
                while not stop.is_set():
                    code = bw_domain() + f"\n# cycle {cycle} write {sent[0]} nonce {rng.random()!r}\n"
                    sent[0] += 1
                    try:
                        res = sess.tool("generate_domain", {"workspace": ws, "code": code}, timeout=30)
                    except Exception:  # noqa: BLE001 - the connection dies with the server
                        return
                    data = structured(res)
                    if res.get("isError") or not data.get("accepted"):
                        errors_seen.append(str(data)[:300])
                        continue
                    confirmed[int(data["version"])] = _sha(code)

            th = threading.Thread(target=writer, daemon=True)
            th.start()
            time.sleep(rng.uniform(0.05, max_kill_after_s))
            family = descendants(srv.pid)
            srv.kill9()
            stop.set()
            th.join(30)
            orphans = wait_gone(family, 15)
            rows, check = _db_rows(home / "workspaces.sqlite3", ws)
            versions = [r[0] for r in rows]
            stored = {r[0]: r[1] for r in rows}
            bad_hash = [r[0] for r in rows if _sha(r[2]) != r[1]]
            lost = sorted(v for v, h in confirmed.items() if stored.get(v) != h)
            gaps = versions != list(range(1, len(versions) + 1))
            t1 = time.perf_counter()
            srv = ServerProc(home)
            srv.start()
            restart_s.append(time.perf_counter() - t1)
            s = RawSession(srv.port)
            s.open()
            view = structured(s.tool("get_workspace", {"workspace": ws}))
            current = (view.get("versions") or {}).get("domain")
            row = {"cycle": cycle, "writes_sent": sent[0], "confirmed_total": len(confirmed),
                   "stored_versions": len(versions), "lost": lost, "bad_hash": bad_hash, "gaps": gaps,
                   "integrity": check, "orphans": sorted(orphans), "current_after_restart": current,
                   "write_errors": errors_seen[:3]}
            per_cycle.append(row)
            if lost or bad_hash or gaps or check != "ok" or orphans or current != (versions[-1] if versions else None) \
                    or errors_seen:
                failures.append(json.dumps(row))
    finally:
        srv.stop()
    return {
        "cycles": cycles, "confirmed_versions": len(confirmed), "cycles_with_zero_loss": sum(
            1 for r in per_cycle if not r["lost"] and not r["bad_hash"] and not r["gaps"] and r["integrity"] == "ok"),
        "world_started": world_started, "world_procs_first_kill": world_procs,
        "restart_p50_s": pct_or_none(restart_s, 0.5), "restart_max_s": round(max(restart_s), 2),
        "failures": failures, "per_cycle": per_cycle,
    }


def run_world_exit(workdir: Path) -> dict:
    """A world process (pybullet, started by reset_world) must end with the server: after SIGTERM and
    after kill -9 (it reads the server's pipe, so the kill leaves it at EOF)."""
    rows = []
    for how in ("sigterm", "kill9"):
        srv = ServerProc(Path(workdir) / how / "home").start()
        try:
            s = RawSession(srv.port)
            s.open()
            before = descendants(srv.pid)
            res = s.tool("reset_world", {"world": "tabletop"}, timeout=120)
            family = descendants(srv.pid)
            worlds = sorted(p for p in family - before if "world" in cmdline(p))
            if how == "sigterm":
                srv.stop()
            else:
                srv.kill9()
            t0 = time.monotonic()
            left = sorted(wait_gone(family, 20))
            rows.append({"how": how, "reset_ok": not res.get("isError"), "world_procs": len(worlds), "left": left,
                         "gone_s": round(time.monotonic() - t0, 2)})
        finally:
            srv.stop()
    return {"rows": rows, "ok": all(r["reset_ok"] and r["world_procs"] and not r["left"] for r in rows)}
