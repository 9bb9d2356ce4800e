"""Importing the agent layer loads no ops, server or mcp module, and the package is built bottom up."""

from __future__ import annotations

import json
import subprocess
import sys


def test_importing_the_agents_imports_no_ops_server_or_mcp_module():
    code = ("import sys, json, tapas_mcp.agents; print(json.dumps(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('mcp', 'mcp_types') or m.startswith(('tapas_mcp.ops', 'tapas_mcp.server')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_the_agents_package_is_built_bottom_up():
    """turns (the turn loop) and prompts (the prompt files) are the bottom of the package, models only
    builds on turns (cycles and the layers of the whole package: tests/test_layering.py)."""
    from tests.test_layering import check, module_sources

    edges = check(module_sources()).edges
    graph: dict[str, set[str]] = {}
    for e in edges:
        if e.importer.startswith("tapas_mcp.agents.") and e.imported.startswith("tapas_mcp.agents."):
            graph.setdefault(e.importer.split(".")[2], set()).add(e.imported.split(".")[2])
    assert not graph.get("turns") and not graph.get("prompts") and graph.get("models", set()) <= {"turns"}
    assert graph["session"] <= {"models", "turns", "prompts"} and "generators" in graph
