"""TEST-ONLY job kinds. Loaded only by ``SandboxPool(settings, test_jobs=True)``.

``exec_unchecked`` runs arbitrary Python **without the AST gate** inside the hardened child, so the
tests can prove that the OS layers (not the gate) contain hostile code. Production code never
creates a pool with ``test_jobs=True`` and the MCP server never passes a client-chosen ``kind``.
"""

from __future__ import annotations

__all__ = ["TEST_JOBS"]


def _exec_unchecked(payload: dict) -> dict:
    namespace: dict = {"__name__": "__sandboxed__"}
    exec(compile(payload["code"], "<unchecked>", "exec"), namespace)  # noqa: S102 - deliberate, test only
    value = namespace.get("result")
    return {"result": value if isinstance(value, (str, int, float, bool, list, dict, type(None))) else repr(value)}


TEST_JOBS = {"exec_unchecked": _exec_unchecked}
