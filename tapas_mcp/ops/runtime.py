"""The composition root: one :class:`Runtime` per server (lifespan), CLI run or benchmark holds
every long-lived service and is passed explicitly to the operations.

``Runtime.open(settings)`` builds the defaults (workspace store, sandbox pool, LLM services from
the environment, world manager); the procedural-memory store and the documentation retriever are
opened on first use over the runtime's own :class:`~tapas_mcp.memory.chroma.ChromaServices` (its
chromadb clients and one embedding-model load, shared by both), and :meth:`Runtime.close` closes
them all: no service lives in a module-level cache. Tests inject fakes through the
constructor (``Runtime(settings=…, store=…, pool=…, llm=LLMServices(scripted_factory))``).
"""

from __future__ import annotations

import copy
import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import anyio

from tapas_mcp.config import AgentSettings, LLMConfig, Settings, llm_configured, load_llm_config, load_settings
from tapas_mcp.errors import Busy, TapasError
from tapas_mcp.memory.chroma import ChromaServices  # cheap: chromadb loads on the first client
from tapas_mcp.planning.sandbox import SandboxPool
from tapas_mcp.workspaces import WorkspaceStore
from tapas_mcp.world import WorldManager

if TYPE_CHECKING:  # pragma: no cover - imported on first use (fast server start)
    from tapas_mcp.llm import LLMBackend

__all__ = ["Runtime", "LLMServices", "BackendFactory"]

log = logging.getLogger(__name__)

BackendFactory = Callable[[str], "LLMBackend"]


class LLMServices:
    """Backends per agent (built once, reused), usage accounting and loop options.

    ``backend_factory`` (``agent -> LLMBackend``) replaces the configured providers (tests: a
    ScriptedBackend per agent); without it the backends come from the ``llm`` section of
    ``settings`` (or, given ``env``, of the settings loaded from those variables).
    """

    def __init__(self, backend_factory: BackendFactory | None = None, *, options: AgentSettings | None = None,
                 env: Mapping[str, str] | None = None, settings: Settings | None = None) -> None:
        from tapas_mcp.llm import UsageMeter  # lazy: the llm package loads httpx and every provider (~190 ms)

        self._factory = backend_factory
        self._env = env
        self._settings = settings if env is None else None  # ``env``: a test's or a benchmark's variables
        self.options: AgentSettings = options or (self._settings.agent if self._settings is not None
                                                  else load_settings(env).agent)
        self.meter = UsageMeter()
        self._backends: dict[str, LLMBackend] = {}

    @property
    def configured(self) -> bool:
        return self._factory is not None or (
            self._settings.llm.configured if self._settings is not None else llm_configured(self._env))

    def _config(self) -> LLMConfig:
        """The LLM section of the settings (or of the variables ``env`` a test or benchmark gave)."""
        return self._settings.llm if self._settings is not None else load_llm_config(self._env)

    def require(self) -> None:
        """Raise ``llm_not_configured`` (says client-authored mode exists) when no backend can be built."""
        from tapas_mcp.llm import not_configured_error  # lazy: as UsageMeter above

        if not self.configured:
            raise not_configured_error()

    def uses_sampling(self, agent: str) -> bool:
        """True when ``agent`` is configured for MCP client sampling (a per-call bridge is needed)."""
        if self._factory is not None:
            return False
        try:
            return self._config().for_agent(agent).provider == "sampling"
        except TapasError:
            return False

    def backend(self, agent: str, *, sampling_bridge: Any = None) -> LLMBackend:
        """The metered backend of ``agent`` (``ConfigError`` when none is configured).

        Provider ``sampling`` needs ``sampling_bridge`` (the current MCP request's); such backends
        are built per call, all others once and reused.
        """
        from tapas_mcp.llm import MeteredBackend, make_backend  # lazy: as UsageMeter above

        if self.uses_sampling(agent):
            raw = make_backend(self._config(), agent=agent,
                               sampling_bridge=sampling_bridge)
            return MeteredBackend(raw, self.meter, agent=agent)
        if agent not in self._backends:
            raw = (self._factory(agent) if self._factory is not None
                   else make_backend(self._config(), agent=agent))
            self._backends[agent] = MeteredBackend(raw, self.meter, agent=agent)
        return self._backends[agent]

    def close(self) -> None:
        for b in self._backends.values():
            close = getattr(b, "close", None)
            if close:
                close()
        self._backends.clear()


@dataclass
class Runtime:
    """Settings, workspace store, sandbox pool, LLM services, worlds, memory and retriever."""

    settings: Settings
    store: "WorkspaceStore"  # noqa: F821 - imported lazily
    pool: "SandboxPool"  # noqa: F821
    llm: LLMServices = field(default_factory=LLMServices)
    worlds: "WorldManager | None" = None  # noqa: F821
    memory: Any = None  #: the procedural-memory store (opened on first use when None)
    retriever: Any = None  #: the UP-documentation retriever (built on first use when None)
    chroma: "ChromaServices" = field(default=None, repr=False)  # noqa: F821 - the chromadb clients and embeddings
    _limiter: threading.BoundedSemaphore = field(init=False, repr=False)
    _open_lock: threading.Lock = field(init=False, repr=False, default_factory=threading.Lock)
    _warming: threading.Thread | None = field(default=None, init=False, repr=False)
    #: the runtime an owner's view (:meth:`for_owner`) was made from (None: this is the root)
    _root: "Runtime | None" = field(default=None, init=False, repr=False)
    _views: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self._limiter = threading.BoundedSemaphore(self.settings.max_concurrency)
        if self.chroma is None:
            self.chroma = ChromaServices()

    def for_owner(self, owner: str) -> "Runtime":
        """The runtime as ``owner`` sees it: the same services (sandbox pool, LLM services, worlds,
        memory, retriever, concurrency limit), with a store that sees only ``owner``'s workspaces
        (:meth:`WorkspaceStore.for_owner <tapas_mcp.workspaces.WorkspaceStore.for_owner>`). Views
        are cached per owner and are never closed themselves (:meth:`close` of the root closes all)."""
        root = self._root or self
        if owner == root.store.owner:
            return root
        with root._open_lock:
            view = root._views.get(owner)
            if view is None:
                view = copy.copy(root)
                view.store = root.store.for_owner(owner)
                view._root = root
                root._views[owner] = view
            return view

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
        warming = (self._root or self)._warming
        return warming is not None and warming.is_alive()

    async def ready(self) -> None:
        """Wait (cancellably) until a background warm-up has finished."""
        while self.warming:
            await anyio.sleep(0.02)

    @classmethod
    def open(cls, settings: Settings | None = None, *, llm: LLMServices | None = None, **services: Any) -> "Runtime":
        """The default services for ``settings``; keyword arguments replace any of them."""
        settings = settings or load_settings()
        settings.home.mkdir(parents=True, exist_ok=True, mode=0o700)
        store = services.pop("store", None) or WorkspaceStore.from_settings(settings)  # text caps from the settings
        pool = services.pop("pool", None) or SandboxPool(settings)
        worlds = services.pop("worlds", None) or WorldManager()  # cheap: world processes start on first use
        log.info("runtime open: home=%s sandbox=%s", settings.home, settings.sandbox_mode)
        return cls(settings=settings, store=store, pool=pool, llm=llm or LLMServices(settings=settings), worlds=worlds,
                   **services)

    def close(self) -> None:
        if self._root is not None:  # an owner's view: the root owns the services
            return
        if self._warming is not None:  # no zygote may start after the pool closed
            self._warming.join(timeout=60)
        try:
            if self.worlds is not None:
                self.worlds.close()
            self.llm.close()
            with self._open_lock:
                for service in (self.memory, self.retriever):
                    close = getattr(service, "close", None)
                    if close is not None:
                        close()
                self.chroma.close()
        finally:
            try:
                self.pool.close()
            finally:
                self.store.close()

    def memory_store(self):
        """The procedural-memory store (``TAPAS_CHROMA_URL`` or under ``settings.home``)."""
        if self._root is not None:  # shared by every owner's view
            return self._root.memory_store()
        with self._open_lock:
            if self.memory is None:
                from tapas_mcp.memory.store import MemoryStore  # lazy: off the server start, opened on first use

                self.memory = MemoryStore(self.settings, services=self.chroma)
            return self.memory

    def doc_retriever(self):
        """The RAG index over the UP documentation (built or loaded on first use)."""
        if self._root is not None:
            return self._root.doc_retriever()
        with self._open_lock:
            if self.retriever is None:
                from tapas_mcp.rag.index import build_index  # lazy: numpy and the corpus (~200 ms), first debug only

                self.retriever = build_index(None, settings=self.settings, services=self.chroma)
            return self.retriever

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
