"""Call and token accounting per agent (thread-safe), reported in every tool result.

``meter = UsageMeter()``; wrap a backend with :class:`MeteredBackend` (``make_backend(...,
meter=meter)`` does it) or call :meth:`UsageMeter.record` yourself. ``meter.snapshot()`` is a
pydantic model; ``later.since(earlier)`` gives the usage of one tool call.
"""

from __future__ import annotations

import threading
import time

from pydantic import BaseModel, Field, computed_field

from tapas_mcp.llm.types import LLMRequest, LLMResponse

__all__ = ["AgentUsage", "UsageSnapshot", "UsageMeter", "MeteredBackend"]


class AgentUsage(BaseModel):
    """Totals for one agent (or for everything)."""

    calls: int = Field(default=0, description="LLM calls made, failed ones included")
    errors: int = Field(default=0, description="calls that raised")
    input_tokens: int = 0
    output_tokens: int = 0
    latency_s: float = 0.0
    estimated: bool = Field(default=False, description="some token counts are estimates (no provider usage)")

    @computed_field  # type: ignore[prop-decorator]
    @property
    def total_tokens(self) -> int:
        return self.input_tokens + self.output_tokens

    def _add(self, other: "AgentUsage") -> None:
        self.calls += other.calls
        self.errors += other.errors
        self.input_tokens += other.input_tokens
        self.output_tokens += other.output_tokens
        self.latency_s = round(self.latency_s + other.latency_s, 6)
        self.estimated = self.estimated or other.estimated

    def _minus(self, other: "AgentUsage") -> "AgentUsage":
        return AgentUsage(
            calls=self.calls - other.calls,
            errors=self.errors - other.errors,
            input_tokens=self.input_tokens - other.input_tokens,
            output_tokens=self.output_tokens - other.output_tokens,
            latency_s=round(self.latency_s - other.latency_s, 6),
            estimated=self.estimated,
        )


class UsageSnapshot(AgentUsage):
    """Totals plus a per-agent breakdown (agent ``"?"`` for calls without ``metadata['agent']``)."""

    agents: dict[str, AgentUsage] = Field(default_factory=dict)

    def plus(self, other: "UsageSnapshot") -> "UsageSnapshot":
        """The usage of both (e.g. the rounds of one call that was suspended and continued)."""
        agents = {k: v.model_copy() for k, v in self.agents.items()}
        for name, a in other.agents.items():
            agents.setdefault(name, AgentUsage())._add(a)
        total = UsageSnapshot()
        total._add(self)
        total._add(other)
        total.agents = dict(sorted(agents.items()))
        return total

    def since(self, earlier: "UsageSnapshot") -> "UsageSnapshot":
        """The usage between ``earlier`` and this snapshot (agents with no new call are dropped)."""
        base = AgentUsage._minus(self, earlier)
        agents = {}
        for name, a in self.agents.items():
            d = a._minus(earlier.agents.get(name, AgentUsage()))
            if d.calls or d.errors:
                agents[name] = d
        return UsageSnapshot(**base.model_dump(), agents=agents)


class UsageMeter:
    """Thread-safe accumulator of LLM calls per agent."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._agents: dict[str, AgentUsage] = {}

    def record(self, agent: str | None, response: LLMResponse) -> None:
        u = AgentUsage(
            calls=1,
            input_tokens=response.usage.input_tokens,
            output_tokens=response.usage.output_tokens,
            latency_s=response.latency_s,
            estimated=response.usage.estimated,
        )
        with self._lock:
            self._agents.setdefault(agent or "?", AgentUsage())._add(u)

    def record_error(self, agent: str | None, latency_s: float = 0.0) -> None:
        with self._lock:
            self._agents.setdefault(agent or "?", AgentUsage())._add(AgentUsage(calls=1, errors=1, latency_s=latency_s))

    def snapshot(self) -> UsageSnapshot:
        with self._lock:
            agents = {k: v.model_copy() for k, v in sorted(self._agents.items())}
        total = UsageSnapshot()
        for a in agents.values():
            total._add(a)
        total.agents = agents
        return total

    def reset(self) -> None:
        with self._lock:
            self._agents.clear()


class MeteredBackend:
    """Wraps a backend; records every call (and failure) in a :class:`UsageMeter`. The agent is
    ``request.metadata['agent']``, else the ``agent`` given here."""

    def __init__(self, backend, meter: UsageMeter, *, agent: str | None = None) -> None:
        self.backend = backend
        self.meter = meter
        self.agent = agent
        self.provider = backend.provider
        self.model = backend.model

    def __repr__(self) -> str:
        return f"MeteredBackend({self.backend!r}, agent={self.agent!r})"

    def complete(self, request: LLMRequest) -> LLMResponse:
        agent = request.agent or self.agent
        t0 = time.monotonic()
        try:
            resp = self.backend.complete(request)
        except Exception:
            self.meter.record_error(agent, time.monotonic() - t0)
            raise
        self.meter.record(agent, resp)
        return resp

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        agent = request.agent or self.agent
        t0 = time.monotonic()
        try:
            resp = await self.backend.acomplete(request)
        except BaseException:
            self.meter.record_error(agent, time.monotonic() - t0)
            raise
        self.meter.record(agent, resp)
        return resp

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close:
            close()
