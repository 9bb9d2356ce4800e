"""requirements.lock as data: the pinned set CI tests (read by .ci/newest_smoke.py and
tests/test_dependencies.py; docs/DEPENDENCIES.md says how the lock is made and refreshed).

The lock is ``uv pip compile --universal --generate-hashes`` output: one ``name==version`` per
entry, an optional environment marker after ``;`` (a package that only some platforms or Python
versions need, or a version that only they get), ``--hash`` options on continuation lines and
``# via`` comments. Markers are evaluated with ``packaging`` (a dependency of the project's
dependencies, so present in every venv installed from the lock or the project).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"


def canonical(name: str) -> str:
    """PEP 503 normalised distribution name (``Pillow`` -> ``pillow``, ``up_tamer`` -> ``up-tamer``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


@dataclass(frozen=True)
class Pin:
    name: str  # canonical
    version: str
    marker: str | None
    hashes: tuple[str, ...]

    def applies(self, environment: dict[str, str] | None = None) -> bool:
        """True when this interpreter (or ``environment``, PEP 508 marker variables) installs the pin."""
        if not self.marker:
            return True
        from packaging.markers import Marker

        return Marker(self.marker).evaluate(environment)


def read_lock(path: Path = LOCK) -> list[Pin]:
    """Every entry of the lock; ValueError for a line that is not ``name==version [; marker] --hash ...``."""
    logical: list[str] = []
    current = ""
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        current += " " + line.rstrip("\\").strip()
        if not line.endswith("\\"):
            logical.append(current.strip())
            current = ""
    if current.strip():
        logical.append(current.strip())
    pins = []
    for entry in logical:
        spec, *hashes = (part.strip() for part in entry.split("--hash="))
        requirement, _, marker = (s.strip() for s in spec.partition(";"))
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s=]+)", requirement)
        if not m:
            raise ValueError(f"{path.name}: not an exact pin: {entry[:120]!r}")
        pins.append(Pin(canonical(m.group(1)), m.group(2), marker or None, tuple(hashes)))
    return pins


def locked_versions(path: Path = LOCK, environment: dict[str, str] | None = None) -> dict[str, str]:
    """{canonical name: version} that this interpreter (or ``environment``) gets from the lock."""
    return {p.name: p.version for p in read_lock(path) if p.applies(environment)}
