"""Dependencies are chosen, bounded and locked (docs/DEPENDENCIES.md): every requirement of
pyproject.toml has an upper bound, requirements.lock pins every package (hashed) inside those
ranges, and README's quick-start commands install from the lock."""

from __future__ import annotations

import importlib.util
import re
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("ci_lockfile", REPO / ".ci" / "lockfile.py")
lockfile = sys.modules.setdefault("ci_lockfile", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(lockfile)

PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
RUNTIME = [Requirement(r) for r in PYPROJECT["project"]["dependencies"]]
# every extra is in the lock (the test tools, and the PostgreSQL driver of the workspace store)
TEST = [Requirement(r) for group in PYPROJECT["project"]["optional-dependencies"].values() for r in group]
BUILD = [Requirement(r) for r in PYPROJECT["build-system"]["requires"]]


@pytest.mark.parametrize("req", RUNTIME + TEST + BUILD, ids=str)
def test_every_requirement_has_a_lower_and_an_upper_bound(req):
    ops = {s.operator for s in req.specifier}
    assert ops & {"<", "<=", "==", "~="}, f"{req}: no upper bound (docs/DEPENDENCIES.md, 'Bounds')"
    assert ops & {">=", "==", "~="}, f"{req}: no lower bound"


def test_the_lock_pins_every_requirement_inside_its_range():
    locked = lockfile.locked_versions()
    for req in RUNTIME + TEST:
        name = lockfile.canonical(req.name)
        assert name in locked, f"{name} is not in requirements.lock: refresh it (docs/DEPENDENCIES.md)"
        assert req.specifier.contains(locked[name], prereleases=True), (
            f"requirements.lock has {name}=={locked[name]}, outside {req}: refresh it (docs/DEPENDENCIES.md)")


def test_every_lock_entry_is_an_exact_hashed_pin():
    pins = lockfile.read_lock()
    assert len(pins) > 50  # the full resolved set, not only the direct requirements
    for pin in pins:
        assert pin.hashes and all(re.fullmatch(r"sha256:[0-9a-f]{64}", h) for h in pin.hashes), pin.name
    # one version per package for this interpreter: markers split versions, never duplicate them
    applying = [p.name for p in pins if p.applies()]
    assert len(applying) == len(set(applying))
    assert "tapas-mcp" not in applying  # the project itself is installed with --no-deps on top


def test_lock_parser_reads_markers_and_continuations(tmp_path):
    lock = tmp_path / "requirements.lock"
    lock.write_text("# header\nalpha==1.0 \\\n    --hash=sha256:" + "a" * 64 + "\n    # via x\n"
                    "beta==2.0 ; python_full_version < '3.0' \\\n    --hash=sha256:" + "b" * 64 + "\n"
                    "beta==3.0 ; python_full_version >= '3.0' \\\n    --hash=sha256:" + "c" * 64 + "\n")
    assert lockfile.locked_versions(lock) == {"alpha": "1.0", "beta": "3.0"}
    lock.write_text("gamma>=1 \\\n    --hash=sha256:" + "d" * 64 + "\n")
    with pytest.raises(ValueError, match="not an exact pin"):
        lockfile.read_lock(lock)


@pytest.mark.parametrize("block", ["demo-command", "test-command"])
def test_readme_quick_start_installs_from_the_lock(block):
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(rf"<!-- {block}:start -->(.*?)<!-- {block}:end -->", readme, re.S)
    assert m, f"README.md has no {block} block"
    cmd = m.group(1)
    assert "pip install -q -r requirements.lock" in cmd and "--no-deps -e ." in cmd, cmd
    assert cmd.index("-r requirements.lock") < cmd.index("--no-deps -e ."), "the lock first, then the project"
