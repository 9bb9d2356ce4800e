"""The long-lived resources every operation needs: settings, workspace store, sandbox pool."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import anyio

from tapas_mcp.config import Settings, load_settings
from tapas_mcp.errors import Busy

__all__ = ["Runtime"]

log = logging.getLogger(__name__)


@dataclass
class Runtime:
    """Owns the store and the sandbox pool; opened once per server (lifespan) or per CLI run."""

    settings: Settings
    store: "WorkspaceStore"  # noqa: F821 - imported lazily
    pool: "SandboxPool"  # noqa: F821
    _limiter: threading.BoundedSemaphore = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._limiter = threading.BoundedSemaphore(self.settings.max_concurrency)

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
        try:
            self.pool.close()
        finally:
            self.store.close()

    async def heavy(self, fn, *args, **kwargs):
        """Run a heavy coroutine under the concurrency limit; answer Busy instead of queueing forever."""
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
