"""The agent layer knows nothing of ops, server or mcp, and has no import cycle inside it."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

AGENTS = Path(__file__).resolve().parents[2] / "tapas_mcp" / "agents"


def test_importing_the_agents_imports_no_ops_server_or_mcp_module():
    code = ("import sys, json, tapas_mcp.agents; print(json.dumps(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('mcp', 'mcp_types') or m.startswith(('tapas_mcp.ops', 'tapas_mcp.server')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def _runtime_imports(path: Path) -> set[str]:
    """tapas_mcp.agents.* modules imported by ``path`` outside ``if TYPE_CHECKING:`` blocks."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.ImportFrom) and (child.module or "").startswith("tapas_mcp.agents."):
                found.add(child.module.split(".")[2])
            elif isinstance(child, ast.Import):
                found.update(a.name.split(".")[2] for a in child.names if a.name.startswith("tapas_mcp.agents."))
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return found


def test_no_import_cycle_inside_the_agents_package():
    graph = {p.stem: _runtime_imports(p) for p in AGENTS.glob("*.py") if p.stem != "__init__"}
    # turns (the turn loop) and prompts (the prompt files) are the bottom of the package, models only builds on turns
    assert graph["turns"] == set() and graph["prompts"] == set() and graph["models"] <= {"turns"}
    assert graph["session"] <= {"models", "turns", "prompts"} and "generators" in graph
    state: dict[str, int] = {}

    def cyclic(node: str) -> bool:  # depth-first search: 1 = on the stack, 2 = done
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1 or (state.get(nxt) is None and cyclic(nxt)):
                return True
        state[node] = 2
        return False

    assert not any(cyclic(n) for n in graph if n not in state), graph
