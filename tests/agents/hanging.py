"""An LLM backend that never answers, to test that cancelling an agent cancels its LLM call."""

from __future__ import annotations

from collections.abc import Awaitable, Callable

import anyio

from tapas_mcp.llm import LLMBackend, LLMRequest, LLMResponse


class HangingBackend:
    """``acomplete`` waits forever; it records the agent of every call that was cancelled."""

    provider = model = "hanging"

    def __init__(self) -> None:
        self.started = anyio.Event()
        self.cancelled: list[str | None] = []

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        self.started.set()
        try:
            await anyio.sleep_forever()
        except anyio.get_cancelled_exc_class():
            self.cancelled.append(request.agent)
            raise
        raise AssertionError("unreachable")


async def cancel_in_flight(run: Callable[[LLMBackend], Awaitable[object]]) -> list[str | None]:
    """Start ``run(backend)``, cancel it once its LLM call is in flight; the agents of the cancelled calls."""
    backend = HangingBackend()
    with anyio.fail_after(10):  # a call that ignores the cancellation fails the test instead of hanging it
        async with anyio.create_task_group() as tg:
            tg.start_soon(run, backend)
            await backend.started.wait()
            tg.cancel_scope.cancel()
    return backend.cancelled
