"""The test harness: ``tapas-mcp bench system|reliability|hostile|replicas`` from a source checkout.

Not part of the product and not in its wheel: these benchmarks measure our own costs and attack the
real server (hostile-code corpus from ``resources/security/``, fuzzing, load, crash-restart, a fake
LLM provider from ``tests/llm/``), so they need the repository. The tests in ``tests/reliability``
and ``tests/bench`` call the same functions. The paper's benchmarks (``llmp``, ``adapt``,
``report``) are product code in :mod:`tapas_mcp.bench`.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["REPO"]

#: the source checkout this harness lives in
REPO = Path(__file__).resolve().parents[1]
