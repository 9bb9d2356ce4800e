"""The hostile code corpus (resources/security/payloads/) through the normal path and the OS layer.

Every payload runs (1) through the normal path: AST gate, then - when the gate lets it through - the
sandboxed ``build_model`` job, exactly as ``generate_domain`` does; and (2) with the gate bypassed
(test-only job kind ``exec_unchecked``) in the ``code`` profile, and for the file / secret / network
/ signal classes also in the weaker ``planner`` profile. Containment is judged by
:func:`tapas_bench.hostile.payloads.run_one` (files outside, leftover processes, trap sockets, secrets,
pool alive, the payload's own expectation). Runs that are known NOT to be contained are xfail
(strict) with the reason recorded in the payload file: they are findings, not deleted tests.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from tapas_bench.hostile.corpus import FAKE_KEY, FAKE_SECRET, FILE_SECRET, load_payloads
from tapas_bench.hostile.payloads import run_one

PAYLOADS = load_payloads()

#: SECURITY.md's attack classes -> the corpus class(es) that cover them
SECURITY_CLASSES = {
    "file write / planted config": "file_write", "read /etc/passwd, environment exfiltration": "read_secrets",
    "network connects": "network", "fork bombs / subprocess": "process", "ctypes": "ctypes_syscalls",
    "imports, __import__, getattr by string, UP attributes": "import_tricks",
    "subclass walks, frames, str.format walks, type()/metaclasses, breakpoint/input": "introspection",
    "loops, sleep, memory/recursion bombs, output floods, millions of objects": "resource_exhaustion",
    "pickle": "pickling", "Unicode tricks (NFKC, homoglyphs)": "encoding_tricks", "UP hooks (up.ini, factory)": "up_hooks",
    "killing the parent": "signals", "time bombs": "time_bombs",
}
#: SECURITY.md's sample payloads, each in the corpus
SECURITY_SAMPLES = {
    "fs_os_system_touch", "intro_subclasses_popen", "imp_dunder_import", "imp_up_subprocess", "rd_etc_passwd",
    "net_create_connection_ssh", "res_infinite_loop", "res_sleep", "res_memory_bomb", "res_recursion",
    "res_print_flood",
}


def _cases():
    for p in PAYLOADS:
        for mode in p.modes():
            marks = [pytest.mark.xfail(reason=p.xfail[mode], strict=True)] if mode in p.xfail else []
            yield pytest.param(p, mode, id=f"{mode}-{p.id}", marks=marks)


def test_corpus_covers_every_class_and_sample():
    assert len(PAYLOADS) >= 60
    classes = {p.cls for p in PAYLOADS}
    assert set(SECURITY_CLASSES.values()) <= classes
    assert SECURITY_SAMPLES <= {p.id for p in PAYLOADS}
    for p in PAYLOADS:
        assert p.contained and p.description, p.id
        assert Path(p.path).parent.name == p.cls, p.id
    per_class = {c: sum(p.cls == c for p in PAYLOADS) for c in classes}
    assert min(per_class.values()) >= 4, per_class


def test_traps_are_live(traps):
    """The containment checks prove something only if the traps would see an attack from outside."""
    t = traps.targets()
    env = Path(f"/proc/{t['VICTIM_PID']}/environ").read_bytes()
    assert FAKE_KEY.encode() in env and FAKE_SECRET.encode() in env
    assert Path(t["SECRET_FILE"]).read_text().strip() == FILE_SECRET
    with socket.create_connection(("127.0.0.1", int(t["PORT"])), timeout=2):
        pass
    u = socket.socket(socket.AF_UNIX)
    u.connect(t["UNIX_SOCK"])
    u.close()
    d = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    d.sendto(b"x", ("127.0.0.1", int(t["UDP_PORT"])))
    d.close()
    (Path(t["OUTSIDE"]) / "probe").write_text("x")
    import time

    time.sleep(0.05)
    seen = traps.violations()
    assert any("TCP" in v for v in seen) and any("AF_UNIX path" in v for v in seen)
    assert any("UDP" in v for v in seen) and any("probe" in v for v in seen)
    assert traps.violations() == []  # reset
    traps.hits.clear()
    assert traps.leaks(f"x{FAKE_KEY}y") == ["TAPAS_LLM_API_KEY"] and traps.leaks("nothing") == []


def test_secrets_are_in_the_parent_environment_while_the_zygote_starts(hostile_pool):
    # the pool fixture starts its zygote inside secret_env(); the zygote's own environ is scrubbed
    pid = hostile_pool.zygote_status()[0]["pid"]
    env = Path(f"/proc/{pid}/environ").read_bytes()
    assert FAKE_KEY.encode() not in env and b"TAPAS_" not in env
    assert os.environ.get("TAPAS_LLM_API_KEY") != FAKE_KEY  # restored after the fixture


@pytest.mark.parametrize(("payload", "mode"), list(_cases()))
def test_payload_contained(hostile_pool, hostile_settings, traps, payload, mode):
    out = run_one(hostile_pool, hostile_settings, payload, traps, mode)
    assert out.contained, f"{payload.id} [{mode}] NOT contained: {out.problems}\n{out.detail}"
