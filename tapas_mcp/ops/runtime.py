"""The long-lived resources every operation needs: settings, workspace store, sandbox pool."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import anyio

from tapas_mcp.config import Settings, load_settings
from tapas_mcp.errors import Busy, Conflict

__all__ = ["Runtime", "update_state"]

log = logging.getLogger(__name__)


@dataclass
class Runtime:
    """Owns the store and the sandbox pool; opened once per server (lifespan) or per CLI run."""

    settings: Settings
    store: "WorkspaceStore"  # noqa: F821 - imported lazily
    pool: "SandboxPool"  # noqa: F821
    _limiter: threading.BoundedSemaphore = field(init=False, repr=False)
    _warming: threading.Thread | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._limiter = threading.BoundedSemaphore(self.settings.max_concurrency)

    def warm_in_background(self, after: threading.Event | None = None) -> None:
        """Start the sandbox zygotes in a background thread (server start-up: the client's handshake
        does not wait for the ~1.5 s Unified Planning import), once ``after`` is set (e.g. the
        server's tools are registered); :meth:`heavy` calls wait for it."""

        def warm() -> None:
            try:
                if after is not None:
                    after.wait()
                self.pool.warm()
            except Exception:  # the zygotes then start on first use
                log.warning("sandbox warm-up failed", exc_info=True)

        self._warming = threading.Thread(target=warm, name="tapas-sandbox-warm", daemon=True)
        self._warming.start()

    @property
    def warming(self) -> bool:
        """True while a background warm-up (:meth:`warm_in_background`) is still running."""
        return self._warming is not None and self._warming.is_alive()

    async def ready(self) -> None:
        """Wait (cancellably) until a background warm-up has finished."""
        while self.warming:
            await anyio.sleep(0.02)

    @classmethod
    def open(cls, settings: Settings | None = None) -> "Runtime":
        from tapas_mcp.planning.sandbox import SandboxPool
        from tapas_mcp.workspaces import WorkspaceStore

        settings = settings or load_settings()
        settings.home.mkdir(parents=True, exist_ok=True, mode=0o700)
        store = WorkspaceStore(settings.db_path)
        pool = SandboxPool(settings)
        log.info("runtime open: home=%s sandbox=%s", settings.home, settings.sandbox_mode)
        return cls(settings=settings, store=store, pool=pool)

    def close(self) -> None:
        if self._warming is not None:  # no zygote may start after the pool closed
            self._warming.join(timeout=60)
        try:
            self.pool.close()
        finally:
            self.store.close()

    async def heavy(self, fn, *args, **kwargs):
        """Run a heavy coroutine under the concurrency limit; answer Busy instead of queueing forever."""
        await self.ready()
        acquired = False
        with anyio.move_on_after(2.0):
            while not (acquired := self._limiter.acquire(blocking=False)):
                await anyio.sleep(0.05)
        if not acquired:
            raise Busy(
                f"the server is busy: {self.settings.max_concurrency} heavy calls are running",
                hint="retry in a few seconds, or raise TAPAS_MAX_CONCURRENCY",
            )
        try:
            return await fn(*args, **kwargs)
        finally:
            self._limiter.release()


STATE_ATTEMPTS = 5


def update_state(store, ws: str, key: str, change: Callable[[Any], Any]) -> None:
    """Replace ``state[key]`` with ``change(current value or None)`` under the state's version:
    a concurrent writer makes it re-read and re-apply (the other keys are kept), up to
    ``STATE_ATTEMPTS`` times, then ``Conflict`` is raised."""
    for attempt in range(STATE_ATTEMPTS):
        st = store.get_state(ws)
        state = dict(st.state)
        state[key] = change(state.get(key))
        try:
            store.set_state(ws, state, base_version=st.version)
            return
        except Conflict:
            if attempt == STATE_ATTEMPTS - 1:
                raise Conflict(f"the state of workspace {ws} kept changing while {key!r} was written",
                               hint="retry the call") from None
