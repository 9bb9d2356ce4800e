"""Shared plumbing of every MCP tool adapter (private to the server package).

* :func:`ok` / :func:`fail` - the result shapes every client can read (docs/CONTRACTS.md, "Tool
  results"): a pydantic model as structured content that conforms to the tool's ``outputSchema``
  (``isError: true`` when it reports a rejected submission, see :func:`is_rejection`), or a
  :class:`~tapas_mcp.errors.TapasError` as ``isError: true`` with *no* structured content and the
  ``ToolError`` JSON (``{"error": {code, message, hint, details}, "workspace"}``) as text;
* :func:`run_tool` - concurrency limit, keep-alive progress (clients cut silent calls at ~60 s),
  structured errors (never a traceback), and the workspace call log.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any

import anyio
from mcp_types import CallToolResult, TextContent
from pydantic import BaseModel

from tapas_mcp.errors import TapasError, internal_error
from tapas_mcp.ops.models import AuthoringResult, ToolError
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server.next_step import with_next_step

__all__ = ["ok", "fail", "is_rejection", "run_tool", "run_in_thread", "Progress", "progress_for", "KEEPALIVE_S"]

log = logging.getLogger("tapas_mcp.server")

KEEPALIVE_S = 5.0


class Progress:
    """Progress notifications of one tool call. Values grow with elapsed time (0.01 per second,
    capped at 0.95) so that keep-alive ticks and agent messages interleave monotonically."""

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.started = time.monotonic()
        self.last = 0.0

    async def _send(self, value: float, message: str) -> None:
        try:
            await self.ctx.report_progress(round(value, 4), 1.0, message)
        except Exception:  # no progress token, closed stream: never fail the call for it
            log.debug("progress notification not delivered", exc_info=True)

    async def __call__(self, message: str) -> None:
        self.last = max(self.last + 1e-4, min(0.95, 0.01 * (time.monotonic() - self.started)))
        await self._send(self.last, message)

    async def done(self, message: str) -> None:
        self.last = 1.0
        await self._send(1.0, message)


def progress_for(ctx: Any) -> Progress | None:
    return None if ctx is None else Progress(ctx)


def _json(model: BaseModel) -> str:
    return model.model_dump_json(exclude_none=True)


def is_rejection(model: BaseModel) -> bool:
    """True for a result that reports a refused submission: code (the client's, or the agents' from a
    description) that did not pass the checks, or a stage submitted before the one it builds on.
    Nothing changed and the caller can fix it, so it is ``isError: true`` (the spec's "execution
    errors the model can fix"); its structured content is still the tool's result model. A question
    for the user (``needs_input``) is not a rejection, nor is an answer such as "unsolvable", "invalid
    plan" or a change request the Domain Generator turned down."""
    if isinstance(model, AuthoringResult):
        return not model.accepted and getattr(model, "status", None) != "needs_input"
    return type(model).__name__ == "PlanTaskResult" and getattr(model, "status", None) == "invalid"


def ok(model: BaseModel) -> CallToolResult:
    """A result model as structured content (it conforms to the tool's ``outputSchema``) and as JSON text,
    its ``next_step`` rendered with the tool's name (``server/next_step.py``)."""
    model = with_next_step(model)
    return CallToolResult(content=[TextContent(type="text", text=_json(model))],
                          structured_content=model.model_dump(mode="json"), is_error=is_rejection(model))


def fail(exc: TapasError, workspace: str | None) -> CallToolResult:
    """A :class:`TapasError` as ``isError: true``: the ``ToolError`` JSON as text, no structured content
    (an error is not the tool's result model, and strict clients validate structured content against
    the ``outputSchema`` whether or not ``isError`` is set)."""
    err = ToolError(error=exc.to_info(), workspace=workspace or (exc.details or {}).get("workspace"))
    return CallToolResult(content=[TextContent(type="text", text=_json(err))], is_error=True)


async def run_tool(
    rt: Runtime,
    tool: str,
    workspace: str | None,
    args_summary: dict[str, Any],
    work: Callable[[], Awaitable[BaseModel]],
    *,
    progress: Progress | None = None,
    heavy: bool = True,
) -> CallToolResult:
    """Run ``work()`` as one tool call (see the module docstring)."""
    started = time.perf_counter()
    result_ws = workspace
    outcome = "ok"

    async def guarded() -> BaseModel:
        if heavy and progress is not None and getattr(rt, "warming", False):
            await progress(f"{tool}: waiting for the sandbox to start (first call after start-up)")
        return await (rt.heavy(work) if heavy else work())

    try:
        box: dict[str, Any] = {}
        async with anyio.create_task_group() as tg:

            async def keepalive() -> None:
                tick = 0
                while True:
                    await anyio.sleep(KEEPALIVE_S)
                    tick += 1
                    if progress is not None:
                        await progress(f"{tool}: still working ({tick * KEEPALIVE_S:g} s)")

            async def body() -> None:
                try:
                    box["model"] = await guarded()
                except Exception as exc:  # re-raised below, outside the task group (no ExceptionGroup)
                    box["error"] = exc
                finally:
                    tg.cancel_scope.cancel()

            tg.start_soon(keepalive)
            tg.start_soon(body)
        if "error" in box:
            raise box["error"]
        model = box["model"]
        result_ws = getattr(model, "workspace", None) or workspace
        if progress is not None:
            await progress.done(f"{tool}: done")
        return ok(model)
    except TapasError as exc:
        outcome = exc.code
        result_ws = result_ws or (exc.details or {}).get("workspace")
        return fail(exc, result_ws)
    except Exception as exc:  # a bug must still answer as structured data
        log.exception("tool %s failed unexpectedly", tool)
        outcome = "internal_error"
        return fail(internal_error(tool, exc), workspace)
    finally:
        if result_ws:
            try:
                rt.store.log_call(result_ws, tool, args_summary, outcome, time.perf_counter() - started)
            except Exception:
                log.debug("call log not written for %s", result_ws, exc_info=True)


async def run_in_thread(tool: str, fn: Callable[[], Any], render: Callable[[Any], CallToolResult] = ok) -> CallToolResult:
    """A light tool (no workspace, no concurrency slot): ``fn()`` in a worker thread, rendered by
    ``render``; errors as structured data."""
    try:
        return render(await anyio.to_thread.run_sync(fn))
    except TapasError as exc:
        return fail(exc, None)
    except Exception as exc:  # a bug must still answer as structured data
        log.exception("tool %s failed unexpectedly", tool)
        return fail(internal_error(tool, exc), None)
