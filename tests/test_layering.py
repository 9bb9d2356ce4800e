"""The whole package's layers, read from the source (every ``import`` in the AST, function-local
and ``TYPE_CHECKING`` ones included).

Allowed direction (docs/ARCHITECTURE.md)::

    cli -> server -> ops -> agents | rag | memory | world | planning -> llm | workspaces
        -> config | errors | results | vocab  (and the package root: tapas_mcp, tapas_mcp._data)

A module imports its own package and the layers below it (packages of one layer may import each
other); the harness (``tapas_mcp.bench``, ``tapas_bench``) sits outside, above everything: it may
import any layer, no layer imports it. No private name (``_x``, or a module ``_x``) is imported
from outside the package that defines it; no two modules import each other, directly or round a
longer loop. An import inside a function is for a module that is optional or heavy at import
(Unified Planning, chromadb, the mcp SDK on a CLI path, ...): every one of a package module says
why with a ``# lazy: <reason>`` comment on its line or the line before (a comment before a run of
such imports covers the run). What exists today and breaks a rule is listed below, each entry with
its reason: the lists can only shrink (a listed entry that no longer occurs fails too, so it is
deleted when fixed).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("tapas_mcp", "tapas_bench")

#: layer of each top-level part (higher imports lower); the harness is above all of them
LAYERS: dict[str, int] = {
    "config": 0, "errors": 0, "results": 0, "vocab": 0, "_data": 0, "": 0,  # "": the package root
    "llm": 1, "workspaces": 1,
    "agents": 2, "rag": 2, "memory": 2, "world": 2, "planning": 2,
    "ops": 3,
    "server": 4,
    "cli": 5, "__main__": 5,
}
HARNESS = 9  # tapas_mcp.bench and tapas_bench

#: (importer, imported) pairs that go up or into the harness - today's, each with its reason
ALLOWED_UPWARD: dict[tuple[str, str], str] = {}

#: (importer, module, name) private names imported from outside their package
ALLOWED_PRIVATE: dict[tuple[str, str, str], str] = {}

#: import cycles (the modules of each strongly connected component)
ALLOWED_CYCLES: dict[frozenset[str], str] = {}

#: modules whose function-local imports of package modules do not all carry a ``lazy:`` reason yet
ALLOWED_UNMARKED: dict[str, str] = {}

#: what the server may import besides itself: the four packages of its contract
SERVER_MAY_IMPORT = {"ops", "errors", "results", "config", "_data", ""}
#: (server module, part) the server imports today outside SERVER_MAY_IMPORT (none left: keep it so)
ALLOWED_SERVER: dict[tuple[str, str], str] = {}


@dataclass(frozen=True)
class Edge:
    importer: str
    imported: str  # the module (or package) the import resolves to
    names: tuple[str, ...]  # ``from m import a, b``: ("a", "b"); ``import m``: ()
    line: int
    local: bool  # inside a function


@dataclass
class Report:
    edges: list[Edge] = field(default_factory=list)
    upward: dict[tuple[str, str], Edge] = field(default_factory=dict)
    private: dict[tuple[str, str, str], Edge] = field(default_factory=dict)
    cycles: list[frozenset[str]] = field(default_factory=list)

    @property
    def local_imports(self) -> int:
        return sum(e.local for e in self.edges)


def module_sources(repo: Path = REPO) -> dict[str, str]:
    """``{"tapas_mcp.ops.runtime": source, "tapas_mcp.ops": source of its __init__, ...}``."""
    out = {}
    for root in ROOTS:
        for path in sorted((repo / root).rglob("*.py")):
            parts = list(path.relative_to(repo).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path.read_text(encoding="utf-8")
    return out


def _part(module: str) -> str:
    """The top-level part a module belongs to (``tapas_mcp.ops.runtime`` -> ``ops``)."""
    bits = module.split(".")
    return bits[1] if len(bits) > 1 else ""


def layer(module: str) -> int:
    if module.startswith("tapas_bench") or _part(module) == "bench":
        return HARNESS
    return LAYERS[_part(module)]


def _package_of(module: str, modules: dict[str, str]) -> str:
    """The package a module is part of (a package is its own)."""
    is_pkg = any(m.startswith(module + ".") for m in modules)
    return module if is_pkg else module.rpartition(".")[0]


def _edges(name: str, source: str, modules: dict[str, str]) -> list[Edge]:
    package = _package_of(name, modules)
    found: list[Edge] = []

    def visit(node: ast.AST, local: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    if a.name.split(".")[0] in ROOTS:
                        found.append(Edge(name, a.name, (), child.lineno, local))
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                if base.split(".")[0] not in ROOTS:
                    continue
                subs = [a.name for a in child.names if f"{base}.{a.name}" in modules]
                rest = tuple(a.name for a in child.names if a.name not in subs)
                found.extend(Edge(name, f"{base}.{s}", (), child.lineno, local) for s in subs)
                if rest or not subs:
                    found.append(Edge(name, base, rest, child.lineno, local))
            visit(child, inner)

    visit(ast.parse(source), False)
    return found


def _private(edge: Edge, modules: dict[str, str]) -> list[tuple[str, str, str]]:
    """The private names ``edge`` takes from outside the package that defines them."""
    out = []
    bits = edge.imported.split(".")
    for i, bit in enumerate(bits):  # a private module: private to the package it is in
        if bit.startswith("_") and not bit.startswith("__"):
            owner = ".".join(bits[:i])
            if not (edge.importer == owner or edge.importer.startswith(owner + ".")):
                out.append((edge.importer, ".".join(bits[: i + 1]), bit))
            break
    owner = _package_of(edge.imported, modules)
    if owner in ROOTS:  # a top-level module (config, results, ...) is a package of its own
        owner = edge.imported
    for n in edge.names:  # a private name: private to the package of the module defining it
        if n.startswith("_") and not n.startswith("__") \
                and not (edge.importer == owner or edge.importer.startswith(owner + ".")):
            out.append((edge.importer, edge.imported, n))
    return out


def _cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on.add(start)
        while work:
            node, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                elif nxt in on:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = set()
                while True:
                    m = stack.pop()
                    on.discard(m)
                    comp.add(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def check(modules: dict[str, str]) -> Report:
    """Every import of ``modules`` (name -> source) judged against the layers."""
    rep = Report()
    for name, source in modules.items():
        rep.edges.extend(_edges(name, source, modules))
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for e in rep.edges:
        if e.imported in modules and e.imported != e.importer:
            graph[e.importer].add(e.imported)
        same_part = _part(e.importer) == _part(e.imported) and layer(e.importer) != HARNESS
        if not same_part and layer(e.imported) > layer(e.importer) \
                or (layer(e.imported) == HARNESS and layer(e.importer) != HARNESS):
            rep.upward.setdefault((e.importer, e.imported), e)
        for key in _private(e, modules):
            rep.private.setdefault(key, e)
    rep.cycles = _cycles(graph)
    return rep


def _is_package_import(node: ast.Import | ast.ImportFrom) -> bool:
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] in ROOTS for a in node.names)
    return bool(node.level) or (node.module or "").split(".")[0] in ROOTS


def unmarked_local_imports(modules: dict[str, str]) -> list[tuple[str, int, str]]:
    """``(module, line, text)`` of every function-local import of a package module in the product
    (``tapas_mcp``) without a ``lazy:`` reason: on one of its lines, as a comment on the line before,
    or on the import right before it (one comment before a run of imports covers the run)."""
    out = []
    for name, source in modules.items():
        if not name.startswith("tapas_mcp"):
            continue
        lines = source.splitlines()
        covered_ends: set[int] = set()  # last lines of the local imports that have a reason

        def visit(node: ast.AST, local: bool) -> None:
            for child in ast.iter_child_nodes(node):
                inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
                if local and isinstance(child, (ast.Import, ast.ImportFrom)) and _is_package_import(child):
                    before = lines[child.lineno - 2].strip() if child.lineno > 1 else ""
                    if any("# lazy:" in text for text in lines[child.lineno - 1:child.end_lineno]) \
                            or (before.startswith("#") and "lazy:" in before) or child.lineno - 1 in covered_ends:
                        covered_ends.add(child.end_lineno)
                    else:
                        out.append((name, child.lineno, lines[child.lineno - 1].strip()))
                visit(child, inner)

        visit(ast.parse(source), False)
    return out


@pytest.fixture(scope="module")
def report() -> Report:
    return check(module_sources())


def _where(e: Edge) -> str:
    return f"{e.importer}:{e.line} imports {e.imported}{' (' + ', '.join(e.names) + ')' if e.names else ''}"


def test_no_new_upward_import(report):
    new = [_where(e) for k, e in sorted(report.upward.items()) if k not in ALLOWED_UPWARD]
    assert not new, "imports against the layers (docs/ARCHITECTURE.md):\n" + "\n".join(new)


def test_no_new_private_name_across_packages(report):
    new = [f"{_where(e)}: {k[2]}" for k, e in sorted(report.private.items()) if k not in ALLOWED_PRIVATE]
    assert not new, "private names used outside their package:\n" + "\n".join(new)


def test_no_new_import_cycle(report):
    new = [sorted(c) for c in report.cycles if not any(c <= a for a in ALLOWED_CYCLES)]
    assert not new, f"import cycles (function-local imports count): {new}"


def test_every_function_local_import_says_why_it_is_lazy():
    new = [f"{m}:{line}: {text}" for m, line, text in unmarked_local_imports(module_sources())
           if m not in ALLOWED_UNMARKED]
    assert not new, "function-local imports without a `# lazy: <reason>` comment (optional or heavy " \
                    "modules only; move the others to the top):\n" + "\n".join(new)


def test_the_allowlists_only_shrink(report):
    """A listed exception that no longer occurs is deleted from the list (so it cannot come back)."""
    assert [k for k in ALLOWED_UPWARD if k not in report.upward] == []
    assert [k for k in ALLOWED_PRIVATE if k not in report.private] == []
    assert [sorted(a) for a in ALLOWED_CYCLES if not any(c == a for c in report.cycles)] == []
    unmarked = {m for m, _, _ in unmarked_local_imports(module_sources())}
    assert sorted(set(ALLOWED_UNMARKED) - unmarked) == []
    assert all(reason.strip() for reason in (*ALLOWED_UPWARD.values(), *ALLOWED_PRIVATE.values(),
                                             *ALLOWED_CYCLES.values(), *ALLOWED_UNMARKED.values()))


def test_the_server_imports_only_ops_errors_results_config(report):
    seen = {(e.importer, _part(e.imported)) for e in report.edges
            if _part(e.importer) == "server" and _part(e.imported) not in SERVER_MAY_IMPORT | {"server"}}
    assert sorted(seen - set(ALLOWED_SERVER)) == [], "the server imports below ops"
    assert sorted(set(ALLOWED_SERVER) - seen) == []  # fixed: delete the entry


def test_every_part_of_the_package_has_a_layer(report):
    parts = {_part(m) for m in module_sources() if m.startswith("tapas_mcp")} - {"bench"}
    assert parts <= set(LAYERS), parts - set(LAYERS)
    assert len(report.edges) > 500  # the walk sees the package's imports (not an empty tree)


def test_nothing_below_the_server_imports_mcp():
    """``server`` is the only layer that speaks MCP; above it the CLI's demo is an MCP client."""
    offenders = []
    for name, source in module_sources().items():
        for node in ast.walk(ast.parse(source)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(m.split(".")[0] in ("mcp", "mcp_types") for m in mods) and layer(name) < LAYERS["server"]:
                offenders.append(name)
    assert offenders == []


# ------------------------------------------------------------------ the checker on planted imports

BASE = {
    "tapas_mcp": "",
    "tapas_mcp.results": "",
    "tapas_mcp.planning": "",
    "tapas_mcp.planning.api": "from tapas_mcp.results import Stage\n",
    "tapas_mcp.planning._up": "",
    "tapas_mcp.ops": "",
    "tapas_mcp.ops.runtime": "from tapas_mcp.planning import api\n",
    "tapas_mcp.server": "",
    "tapas_mcp.server.app": "from tapas_mcp.ops.runtime import Runtime\n",
    "tapas_mcp.bench": "",
    "tapas_mcp.bench.run": "from tapas_mcp.server import app\n",
}


def test_the_checker_passes_a_clean_tree():
    rep = check(BASE)
    assert (rep.upward, rep.private, rep.cycles) == ({}, {}, [])
    assert {(e.importer, e.imported) for e in rep.edges} >= {("tapas_mcp.ops.runtime", "tapas_mcp.planning.api")}


@pytest.mark.parametrize("importer, source, rule", [
    ("tapas_mcp.planning.api", "def f():\n    from tapas_mcp.ops.runtime import Runtime\n", "upward"),
    ("tapas_mcp.results", "import tapas_mcp.server.app\n", "upward"),
    ("tapas_mcp.ops.runtime", "from tapas_mcp.bench import run\n", "upward"),
    ("tapas_mcp.ops.runtime", "from tapas_mcp.planning.api import _hidden\n", "private"),
    ("tapas_mcp.ops.runtime", "from tapas_mcp.planning._up import engine\n", "private"),
    ("tapas_mcp.planning._up", "from . import api\n", None),  # inside its package: fine
    ("tapas_mcp.ops", "from .runtime import Runtime\n", None),
    ("tapas_mcp.planning.api", "from tapas_mcp.planning import _up\n", None),
])
def test_the_checker_finds_a_planted_import(importer, source, rule):
    """An upward import planted in a synthetic tree (also inside a function), a private name or
    module taken across packages: each is reported; the same inside one package is not."""
    rep = check({**BASE, importer: BASE[importer] + source})
    found = {"upward": bool(rep.upward), "private": bool(rep.private)}
    assert found == {"upward": rule == "upward", "private": rule == "private"}, (rep.upward, rep.private)
    if rule == "upward":
        assert any(e.importer == importer for e in rep.upward.values())


def test_the_checker_finds_a_cycle_through_a_function_local_import():
    rep = check({**BASE, "tapas_mcp.planning._up": "def f():\n    from tapas_mcp.planning import api\n",
                 "tapas_mcp.planning.api": "from tapas_mcp.planning._up import engine\n"})
    assert rep.cycles == [frozenset({"tapas_mcp.planning.api", "tapas_mcp.planning._up"})] and not rep.upward
    assert rep.local_imports == 1


def test_a_planted_upward_import_in_a_copy_of_the_package_fails_the_real_check():
    """The whole check on a copy of the real source with one upward import added to a bottom module."""
    modules = module_sources()
    modules["tapas_mcp.results"] += "\n\ndef _late():\n    from tapas_mcp.ops import runtime  # planted\n"
    rep = check(modules)
    new = [k for k in rep.upward if k not in ALLOWED_UPWARD]
    assert new == [("tapas_mcp.results", "tapas_mcp.ops.runtime")]


@pytest.mark.parametrize("source, unmarked", [
    ("def f():\n    from tapas_mcp.planning import api\n", [2]),  # no reason
    ("def f():\n    from tapas_mcp.planning import api  # lazy: UP (heavy)\n", []),
    ("def f():\n    # lazy: UP (heavy)\n    from tapas_mcp.planning import api\n    from . import api\n", []),  # a run
    ("def f():\n    # lazy: UP (heavy)\n    x = 1\n    from tapas_mcp.planning import api\n", [4]),  # not the line before
    ("def f():\n    from tapas_mcp.planning import (\n        api)  # lazy: UP (heavy)\n", []),  # on its last line
    ("def f():\n    # heavy\n    from tapas_mcp.planning import api\n", [3]),  # a comment, but no lazy: reason
    ("def f():\n    import json\n", []),  # not a package module
    ("from tapas_mcp.planning import api\n", []),  # not function-local
])
def test_a_planted_function_local_import_without_a_reason_is_found(source, unmarked):
    modules = {**BASE, "tapas_mcp.ops.runtime": BASE["tapas_mcp.ops.runtime"] + source}
    found = [line - 1 for m, line, _ in unmarked_local_imports(modules) if m == "tapas_mcp.ops.runtime"]
    assert found == unmarked


def test_a_planted_unmarked_import_in_a_copy_of_the_package_fails_the_real_check():
    modules = module_sources()
    modules["tapas_mcp.results"] += "\n\ndef _late():\n    from tapas_mcp.errors import TapasError  # planted\n"
    new = [(m, text) for m, _, text in unmarked_local_imports(modules) if m not in ALLOWED_UNMARKED]
    assert new == [("tapas_mcp.results", "from tapas_mcp.errors import TapasError  # planted")]
