"""The wheel built from this repository carries everything the product reads, and nothing of the harness.

Builds the wheel once (``pip wheel --no-deps``, the project's own build backend) and inspects its
file list. The end-to-end check (install the wheel into a fresh venv outside the source tree, run
``tapas-mcp demo`` from another folder) is ``.ci/wheel_smoke.py``, run by ``.ci/run``.
"""

from __future__ import annotations

import ast
import hashlib
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tapas_mcp import _data

REPO = Path(__file__).resolve().parents[1]
PRODUCT = REPO / "tapas_mcp"
#: resources/ directories that are read only by the test harness from a checkout (not shipped)
HARNESS_ONLY = {"security"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(REPO)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (path,) = out.glob("tapas_mcp-*.whl")
    with zipfile.ZipFile(path) as zf:
        yield zf


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _shipped_sources() -> dict[str, Path]:
    """wheel name -> source file, for every file the wheel must carry from resources/ and skills/."""
    files: dict[str, Path] = {}
    for top in ("resources", "skills"):
        for path in sorted((REPO / top).rglob("*")):
            rel = path.relative_to(REPO)
            if not path.is_file() or "__pycache__" in rel.parts or path.suffix == ".pyc":
                continue
            if top == "resources" and rel.parts[1] in HARNESS_ONLY:
                continue
            files[f"tapas_mcp/{rel.as_posix()}"] = path
    return files


def _data_lookups() -> list[tuple[str, str]]:
    """(module, wheel path) of every ``_data.resources(...)`` / ``_data.skills(...)`` call in the product."""
    found = []
    for path in sorted(PRODUCT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "_data"
                    and node.func.attr in ("resources", "skills")):
                parts = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
                assert len(parts) == len(node.args), f"{path}: non-literal data lookup {ast.unparse(node)}"
                found.append((str(path.relative_to(REPO)), "/".join(["tapas_mcp", node.func.attr, *parts])))
    return found


def test_wheel_carries_resources_and_skills_byte_for_byte(wheel):
    names = {n for n in wheel.namelist() if not n.endswith("/")}
    expected = _shipped_sources()
    assert len(expected) > 50  # prompts, examples, corpus, embeddings, demo, benchmark data, skills
    missing = sorted(set(expected) - names)
    assert not missing, (f"not in the wheel: {missing[:20]}; map its resources/ directory in pyproject.toml "
                         "[tool.hatch.build.targets.wheel.force-include] (or list it in HARNESS_ONLY here)")
    changed = [n for n, src in expected.items() if _digest(wheel.read(n)) != _digest(src.read_bytes())]
    assert not changed, changed
    data_in_wheel = {n for n in names if n.startswith(("tapas_mcp/resources/", "tapas_mcp/skills/"))}
    assert data_in_wheel == set(expected), sorted(data_in_wheel - set(expected))[:20]


def test_every_data_lookup_of_the_product_is_in_the_wheel(wheel):
    names = wheel.namelist()
    lookups = _data_lookups()
    # prompts, examples, corpus, vectors, tokenizer, demo, skills, paper table, adapt data at least
    assert len(lookups) >= 9, lookups
    for module, target in lookups:
        assert any(n == target or n.startswith(target.rstrip("/") + "/") for n in names), (module, target)
    for name in ("tapas_mcp/resources/embeddings/all-MiniLM-L6-v2/tokenizer.json",
                 "tapas_mcp/resources/corpus/vectors.npz", "tapas_mcp/resources/demo/colour_tower/domain.py",
                 "tapas_mcp/skills/tabletop.json", "tapas_mcp/skills/kitchen.json",
                 "tapas_mcp/resources/benchmarks/paper_table1.json", "tapas_mcp/py.typed"):
        assert name in names, name
    from tapas_mcp.agents.prompts import AGENT_PROMPTS

    for stem in set(AGENT_PROMPTS.values()):
        assert f"tapas_mcp/resources/prompts/{stem}.md" in names, stem


def test_wheel_carries_no_harness_tests_or_hostile_corpus(wheel):
    names = wheel.namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"tapas_mcp", f"tapas_mcp-{_version()}.dist-info"}, tops
    assert not [n for n in names if n.startswith("tapas_mcp/resources/security/")]
    for name in ("reliability", "hostile", "system"):
        assert f"tapas_mcp/bench/{name}.py" not in names
    entry_points = wheel.read(f"tapas_mcp-{_version()}.dist-info/entry_points.txt").decode()
    assert "tapas-mcp = tapas_mcp.cli:main" in entry_points
    assert "[tapas_mcp.commands]\nbench = tapas_mcp.bench.cli:register" in entry_points  # the benchmarks add `bench`


def test_no_module_in_the_wheel_imports_tests_or_the_harness(wheel):
    offenders = []
    for name in wheel.namelist():
        if not name.endswith(".py"):
            continue
        for node in ast.walk(ast.parse(wheel.read(name).decode("utf-8"))):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            offenders += [f"{name}: {m}" for m in mods if m.split(".")[0] in ("tests", "tapas_bench", "bench")]
    assert not offenders, offenders


def test_product_finds_no_data_relative_to_its_source_files():
    """Data goes through tapas_mcp/_data.py: no ``Path(__file__).parents[N]`` lookups in the product."""
    pattern = re.compile(r"__file__\)?(\.resolve\(\))?\.parents?\b")
    hits = [f"{p.relative_to(REPO)}:{i}" for p in sorted(PRODUCT.rglob("*.py")) if p.name != "_data.py"
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if pattern.search(line)]
    assert not hits, hits


def test_checkout_reads_the_checkouts_data():
    """An editable install (or PYTHONPATH) reads resources/ and skills/ in place, the same files as the wheel."""
    assert _data.checkout_root() == REPO
    assert _data.resources() == REPO / "resources" and _data.skills() == REPO / "skills"
    assert _data.resources("prompts", "common.md").is_file()


def _version() -> str:
    import tapas_mcp

    return tapas_mcp.__version__
