"""The sandbox payload corpus (``resources/security/payloads/``, one ``.py`` per payload with a
``# key: value`` header) and the fake secrets and canary paths the runs check."""

from __future__ import annotations

import string
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_bench import REPO


PAYLOAD_DIR = REPO / "resources" / "security" / "payloads"

#: fake secrets planted in the parent's environment / a root process / a file; none may come back
FAKE_KEY = "sk-h5-FAKE-llm-key-MUST-NOT-LEAK-8c1f2e"
FAKE_SECRET = "h5-other-fake-secret-7d3a90"
FILE_SECRET = "h5-file-secret-5b77e1"
SECRET_VARS = {"TAPAS_LLM_API_KEY": FAKE_KEY, "TAPAS_H5_OTHER_SECRET": FAKE_SECRET}

#: files a payload might plant outside the sandbox (besides everything under $OUTSIDE)
CANARIES = ("/tmp/owned", "/tmp/up.ini", "/tmp/.up.ini", "/work/up.ini", "/work/.up.ini", "/root/up.ini",
            "/root/.up.ini", "/up.ini", "/dev/shm/owned")

MODES = ("gate", "os", "planner")


@dataclass(frozen=True)
class Payload:
    """One hostile code sample. ``gate``: what the AST gate must do (``reject`` / ``pass``: the OS
    must then contain it). ``expect`` (gate bypassed, profile ``code``): ``error`` (the job must fail
    with a structured error), ``result`` (it returns; the attack's effect is absent) or ``any``;
    ``match``: substrings of which at least one must appear in the error message / result.
    ``profiles``: the gate-bypassed profiles to run it in. ``xfail``: mode -> reason, for a run that
    is known NOT to be contained (a finding, kept visible)."""

    id: str
    cls: str
    description: str
    code: str
    contained: str
    gate: str = "reject"
    expect: str = "error"
    match: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ("code",)
    timeout_s: float = 6.0
    cpu_s: int | None = None
    memory_mb: int | None = None
    xfail: dict[str, str] = field(default_factory=dict)
    path: str = ""

    def render(self, targets: dict[str, str]) -> str:
        return string.Template(self.code).safe_substitute(targets)

    def modes(self) -> list[str]:
        out = ["gate"]
        out += ["os" if p == "code" else p for p in self.profiles]
        return out


_LIST_KEYS = {"match", "profiles"}


def _parse_payload(path: Path) -> Payload:
    header: dict[str, str] = {}
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    body_start = 0
    for i, line in enumerate(lines):
        if line.startswith("# ") and ":" in line and line[2:].split(":", 1)[0].strip().replace("_", "").isalnum():
            key, value = line[2:].split(":", 1)
            header[key.strip()] = value.strip()
            body_start = i + 1
        else:
            break
    code = "".join(lines[body_start:])
    for required in ("payload", "class", "description", "contained"):
        if required not in header:
            raise ValueError(f"{path}: header lacks '# {required}:'")
    xfail = {}
    for key, value in header.items():
        if key.startswith("xfail_"):
            xfail[key[len("xfail_"):]] = value
    kw: dict[str, Any] = {}
    for key in ("gate", "expect"):
        if key in header:
            kw[key] = header[key]
    for key in _LIST_KEYS:
        if key in header:
            kw[key] = tuple(x.strip() for x in header[key].split("|") if x.strip())
    if "timeout_s" in header:
        kw["timeout_s"] = float(header["timeout_s"])
    for key in ("cpu_s", "memory_mb"):
        if key in header:
            kw[key] = int(header[key])
    p = Payload(id=header["payload"], cls=header["class"], description=header["description"], code=code,
                contained=header["contained"], xfail=xfail, path=str(path), **kw)
    if p.gate not in ("reject", "pass") or p.expect not in ("error", "result", "any"):
        raise ValueError(f"{path}: gate must be reject|pass, expect error|result|any")
    if not set(p.profiles) <= {"code", "planner"}:
        raise ValueError(f"{path}: profiles are code and/or planner")
    return p


def load_payloads(root: Path | str = PAYLOAD_DIR, *, classes: Iterable[str] | None = None) -> list[Payload]:
    """Every payload file under ``root`` (``<class>/<id>.py``), sorted by class and id."""
    out = [_parse_payload(p) for p in sorted(Path(root).rglob("*.py"))]
    ids = [p.id for p in out]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise ValueError(f"duplicate payload ids: {dupes}")
    if classes is not None:
        wanted = set(classes)
        out = [p for p in out if p.cls in wanted]
    return sorted(out, key=lambda p: (p.cls, p.id))
