"""The OS-level sandbox for hostile (LLM-written) code and for planners.

Design
------
* :func:`check_code` (:mod:`.gate`) — an AST gate for *feedback*: precise, LLM-readable
  rejections. It is **not** the boundary.
* :class:`SandboxPool` (:mod:`.pool`) — the boundary. It keeps ``settings.sandbox_workers`` zygote
  processes (``python -I``, a minimal environment that never includes the server's variables) that
  imported Unified Planning and the planner plugins once. Every job is a ``fork()`` of a zygote;
  the child hardens itself (:mod:`.harden`: setsid, closed fds, private cwd, rlimits, network
  namespace, uid 65534, no_new_privs, Landlock, seccomp — profile ``code``; a lighter ``planner``
  profile that may exec planners), runs ``JOBS[kind](payload)`` (:mod:`tapas_mcp.planning.jobs`)
  and sends back JSON (size-capped; never pickle). The zygote enforces the wall timeout and kills
  the child's whole process group; it is a child subreaper so nothing is left behind.
* Strictness (``settings.sandbox_mode``): ``strict`` fails closed
  (:class:`~tapas_mcp.errors.SandboxUnavailable`) when a code-profile layer cannot be applied;
  ``best_effort`` runs with what exists and lists the rest in ``SandboxReport.missing``; ``off`` is
  fork + rlimits + timeout only (development).

Usage::

    pool = SandboxPool(settings)
    result = pool.run("build_model", {"parts": [...], "stage": "goal"}, profile="code", timeout_s=20)
    result = await pool.run_async("solve", {...}, profile="planner", timeout_s=60)
    pool.report()   # SandboxReport(mode, layers, missing, zygote)
    pool.close()

The job registry is only reachable through the pool; the server calls it with fixed kinds.
"""

from __future__ import annotations

from tapas_mcp.planning.sandbox.gate import check_code
from tapas_mcp.planning.sandbox.pool import JobOutcome, SandboxPool

__all__ = ["SandboxPool", "JobOutcome", "check_code"]
