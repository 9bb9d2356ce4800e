"""The MCP surface: thin adapters from MCP tools/resources to the plain functions in ``tapas_mcp.ops``.

This is the only package that imports ``mcp``. Every tool:

* takes described, typed parameters (pydantic validates them; unknown arguments are rejected);
* returns a pydantic model as structured content (so the tool advertises an ``outputSchema``);
* answers in the shapes every client can read (``_adapter.ok`` / ``fail``, docs/CONTRACTS.md):
  structured content always conforms to the tool's ``outputSchema``; every
  :class:`~tapas_mcp.errors.TapasError` is ``isError: true`` with the
  :class:`~tapas_mcp.ops.models.ToolError` JSON (code, message, hint) as text and no structured
  content — never a crash, never a traceback;
* keeps long calls alive with progress notifications (clients cut silent calls at ~60 s).
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any

import anyio
from mcp.server import MCPServer
from mcp.server.mcpserver.exceptions import ResourceError
from mcp.server.mcpserver.exceptions import ResourceNotFoundError
from mcp.server.mcpserver.exceptions import ToolError as MCPToolError
from mcp.server.request_state import RequestStateSecurity
from mcp.server.stdio import stdio_server
from mcp.shared.exceptions import MCPError
from mcp.shared.message import SessionMessage
from mcp_types import INTERNAL_ERROR, INVALID_PARAMS, PARSE_ERROR, ErrorData, JSONRPCError
from pydantic import ValidationError

from tapas_mcp import _data
from tapas_mcp import __version__
from tapas_mcp.config import DEFAULT_OWNER, Settings, load_settings
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server import prompts
from tapas_mcp.server._schemas import compact_server
from tapas_mcp.server.http import request_owner

__all__ = ["build_server", "AppContext"]

log = logging.getLogger("tapas_mcp.server")

INSTRUCTIONS = """\
TAPAS-MCP turns planning tasks into verified plans with Unified Planning (UP).
Workflow (client-authored mode, no LLM needed on the server):
  1. generate_domain(code=...)        UP Python: types, fluents, actions, `problem = Problem(...)`
  2. generate_initial_state(workspace, code=...)   objects and initial values
  3. generate_goal(workspace, code=...)            problem.add_goal(...)
  4. solve(workspace)                  planner chosen from the problem kind; the plan is validated
Or: solve(domain_pddl=..., problem_pddl=...) directly. Every result carries `workspace`; pass it on.
Full texts (code, PDDL, plan, history with diffs) are resources under tapas://workspaces/{id}/...
A generic UP example is at tapas://examples/domain.py (and initial_state.py, goal.py).
Many tasks in one world: publish_domain(workspace, name), then start each task with domain_ref=name;
fixes made in one task become the shared domain's next versions, checked (tapas://domains).
"""

SANDBOX_OFF_WARNING = ("the sandbox is OFF (TAPAS_SANDBOX_MODE=off): submitted code runs with no OS confinement "
                       "(development only; use strict or best_effort with untrusted clients or LLMs)")

RESOURCE_ROOT = _data.resources()


#: the owner of the request being handled (HTTP: its token's, :func:`~tapas_mcp.server.http.request_owner`)
_OWNER: ContextVar[str] = ContextVar("tapas_owner", default=DEFAULT_OWNER)


@dataclass
class AppContext:
    """The lifespan's context: ``rt`` is the runtime as the current request's owner sees it."""

    root: Runtime

    @property
    def rt(self) -> Runtime:
        return self.root.for_owner(_OWNER.get())


def _owner_of(ctx: Any) -> str:
    """The owner of a request context (the default owner without an HTTP request: stdio)."""
    return request_owner(getattr(ctx, "request", None))


class _OwnerMiddleware:
    """Every request's handlers (tools, resources, prompts, completion) run with its owner in
    :data:`_OWNER`, which the runtime accessor turns into that owner's view (:meth:`Runtime.for_owner`)."""

    async def __call__(self, ctx: Any, call_next: Any) -> Any:
        reset = _OWNER.set(_owner_of(ctx))
        try:
            return await call_next(ctx)
        finally:
            _OWNER.reset(reset)


# --------------------------------------------------------------------------------------------


class _StrictMCPServer(MCPServer):
    """MCPServer whose tools reject unknown arguments and report argument errors as structured data.

    Its tools may be registered in a background thread started by the lifespan (:func:`build_server`
    with ``lazy_tools``): ``tools/*`` and ``resources/*`` wait for them (a tool module may add
    resources, and a client may read one as its first request: ``listChanged`` is false, so
    what it sees then must be complete); ``initialize`` and prompts do not.

    Over stdio, a line that is not JSON is answered with a JSON-RPC parse error (-32700, id null),
    which the SDK's transport leaves unanswered (:class:`_ParseErrorReplies`).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._tools_ready = threading.Event()
        self._tools_ready.set()
        self._tools_error: BaseException | None = None
        self._pending_tools: Any = None

    def defer_tools(self, register: Any) -> threading.Event:
        """Register the tools later, with ``register()`` in a thread started by :meth:`start_tools`;
        returns the event set once they are registered (or failed)."""
        self._tools_ready.clear()
        self._pending_tools = register
        return self._tools_ready

    def start_tools(self) -> None:
        """Start the deferred registration (idempotent; the lifespan calls it, before the first message)."""
        register, self._pending_tools = self._pending_tools, None
        if register is None:
            return

        def run() -> None:
            try:
                register()
            except BaseException as exc:  # reported to every tools/* request instead of hanging them
                log.exception("registering the tools failed")
                self._tools_error = exc
            finally:
                self._tools_ready.set()

        threading.Thread(target=run, name="tapas-register-tools", daemon=True).start()

    async def _registered(self) -> None:
        """Wait until the deferred registration (if any) has finished, successfully or not."""
        while not self._tools_ready.is_set():
            await anyio.sleep(0.01)

    async def _tools(self) -> None:
        await self._registered()
        if self._tools_error is not None:
            raise MCPError(code=INTERNAL_ERROR, message=f"the server could not start its tools: "
                           f"{type(self._tools_error).__name__}: {self._tools_error}")

    async def list_tools(self):
        await self._tools()
        return await super().list_tools()

    # resources/*: the skeleton's resources are there even when registering the tools failed
    async def list_resources(self):
        await self._registered()
        return await super().list_resources()

    async def list_resource_templates(self):
        await self._registered()
        return await super().list_resource_templates()

    async def read_resource(self, uri, context=None):
        await self._registered()
        return await super().read_resource(uri, context)

    async def run_stdio_async(self) -> None:
        """``MCPServer.run_stdio_async`` with :class:`_ParseErrorReplies` on the read side."""
        async with stdio_server() as (read_stream, write_stream):
            await self._lowlevel_server.run(
                _ParseErrorReplies(read_stream, write_stream), write_stream,
                self._lowlevel_server.create_initialization_options(),
            )

    async def call_tool(self, name: str, arguments: dict[str, Any], context=None):
        from tapas_mcp.server._adapter import fail as _fail  # lazy: the tool adapter loads ops (~150 ms)

        await self._tools()
        tool = self._tool_manager.get_tool(name)
        if tool is None:
            names = sorted(t.name for t in self._tool_manager.list_tools())
            return _fail(InvalidInput(f"there is no tool {name!r}", hint=f"tools: {', '.join(names)}",
                                      details={"tool": name}), None)
        if isinstance(arguments, dict):
            known = set((tool.parameters or {}).get("properties", {}))
            unknown = sorted(set(arguments) - known)
            if unknown:
                return _fail(InvalidInput(
                    f"{name} does not take the argument(s) {', '.join(map(repr, unknown))}",
                    hint=f"known arguments: {', '.join(sorted(known))}", details={"unknown": unknown},
                ), None)
        try:
            return await super().call_tool(name, arguments, context)
        except MCPToolError as exc:
            cause = exc.__cause__
            if isinstance(cause, ValidationError):
                problems = [
                    {"field": ".".join(str(p) for p in e["loc"]), "problem": e["msg"]} for e in cause.errors()[:20]
                ]
                text = "; ".join(f"{p['field']}: {p['problem']}" for p in problems)
                return _fail(InvalidInput(f"invalid arguments for {name}: {text}",
                                          hint="see the tool's input schema", details={"errors": problems}), None)
            raise

    async def get_prompt(self, name: str, arguments: dict[str, Any] | None = None, context=None):
        """A bad prompt name or argument is invalid params (-32602) with the reason, not an internal error."""
        prompt = self._prompt_manager.get_prompt(name)
        if prompt is None:
            known = ", ".join(sorted(p.name for p in self._prompt_manager.list_prompts()))
            raise MCPError(code=INVALID_PARAMS, message=f"unknown prompt {name!r}; prompts: {known}")
        known_args = {a.name for a in prompt.arguments or []}
        unknown = sorted(set(arguments or {}) - known_args)
        if unknown:
            raise MCPError(code=INVALID_PARAMS, message=f"prompt {name} does not take the argument(s) "
                           f"{', '.join(unknown)}; known: {', '.join(sorted(known_args))}")
        try:
            return await super().get_prompt(name, arguments, context)
        except ValueError as exc:
            raise MCPError(code=INVALID_PARAMS, message=str(exc)) from None


def _unanswered_parse_error(item: object) -> bool:
    """``item`` (from the stdio transport's read stream) is a line that is not JSON at all, which the
    SDK drops without a reply (it answers only what it can tell is a request: valid JSON with an id)."""
    if not isinstance(item, ValidationError):
        return False
    errors = item.errors()
    if not errors or errors[0].get("type") != "json_invalid":
        return False
    raw = errors[0].get("input")
    if not isinstance(raw, (str, bytes)) or not raw.strip():
        return False  # blank lines are ignored, as JSON-lines readers do
    try:
        json.loads(raw)
    except json.JSONDecodeError:
        return True
    except (ValueError, RecursionError):  # the SDK answers these itself (it cannot rule out a request)
        return False
    return False


class _ParseErrorReplies:
    """The stdio read stream, answering each line that is not JSON with a JSON-RPC parse error.

    JSON-RPC 2.0 answers a parse error with ``id: null``; MCP allows an error without a request id.
    The reply goes through the transport's own write stream (one writer: frames never interleave);
    the exception item is still passed on to the session, which logs and drops it as before.
    """

    def __init__(self, inner: Any, write_stream: Any) -> None:
        self._inner = inner
        self._write = write_stream

    @property
    def last_context(self) -> Any:  # the sender context the SDK's dispatcher restores per message
        return getattr(self._inner, "last_context", None)

    async def receive(self) -> Any:
        item = await self._inner.receive()
        if _unanswered_parse_error(item):
            log.warning("answered a line that is not JSON with a parse error (-32700)")
            reply = JSONRPCError(jsonrpc="2.0", id=None, error=ErrorData(
                code=PARSE_ERROR, message="Parse error: the line is not JSON (one JSON-RPC message per line)"))
            try:
                await self._write.send(SessionMessage(reply))
            except (anyio.ClosedResourceError, anyio.BrokenResourceError):
                pass
        return item

    def __aiter__(self) -> "_ParseErrorReplies":
        return self

    async def __anext__(self) -> Any:
        try:
            return await self.receive()
        except anyio.EndOfStream:
            raise StopAsyncIteration from None

    async def aclose(self) -> None:
        await self._inner.aclose()

    async def __aenter__(self) -> "_ParseErrorReplies":
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()


def _request_state_security(settings: Settings) -> Any:
    """MRTR request states sealed under the shared ``http_state_key`` (replicas that share it resume
    each other's questions), else under a key of this process; either way bound to the owner of the
    request that asked (the SDK's principal claim): a state presented by another owner is refused
    (``Invalid or expired requestState``, nothing else said), on any replica."""
    key = settings.http.state_key
    secret = key.get_secret_value() if key is not None else os.urandom(32)  # as the SDK's ephemeral()
    return RequestStateSecurity(keys=[secret], bind_principal=_owner_of)


def build_server(settings: Settings | None = None, *, warm: bool = False, lazy_tools: bool = False,
                 llm: "LLMServices | None" = None, **services: Any) -> MCPServer:  # noqa: F821
    """Create the MCP server. The :class:`Runtime` (store, sandbox pool, LLM services, worlds,
    memory, retriever) is built in the lifespan; ``llm`` and ``services`` replace its defaults
    (tests inject scripted backends: ``build_server(settings, llm=LLMServices(factory))``).

    ``warm=True`` (the CLI's ``serve``) starts the sandbox zygotes in the background while the client
    connects, so the first tool call pays little or nothing of the ~1.5 s Unified Planning import.
    ``lazy_tools=True`` (``serve`` over stdio) imports and registers the tools in a background
    thread: ``initialize`` is answered about as fast as by a bare ``MCPServer``; ``tools/list`` and
    ``tools/call`` wait for the tools, the zygotes start after them (bench: ``tapas-mcp bench startup``).
    """
    settings = settings if settings is not None else load_settings()
    instructions = INSTRUCTIONS
    if settings.sandbox_mode == "off":  # said at start (stderr) and to every client that reads the instructions
        log.warning(SANDBOX_OFF_WARNING)
        instructions += f"WARNING: {SANDBOX_OFF_WARNING}.\n"
    holder: dict[str, Any] = {}  # the running server's runtime

    def current() -> Runtime:
        """The running server's runtime as the current request's owner sees it."""
        try:
            return holder["rt"].for_owner(_OWNER.get())
        except KeyError:
            raise TapasError("the server is not running", code="internal_error") from None

    @asynccontextmanager
    async def lifespan(server: MCPServer) -> AsyncIterator[AppContext]:
        rt = Runtime.open(settings, llm=llm, **services)
        holder["rt"] = rt
        mcp.start_tools()  # deferred tools (lazy_tools): imported while the client's handshake is answered
        if warm:  # in the background: the handshake does not wait, the first heavy call does
            rt.warm_in_background(after=tools_ready)
        try:
            yield AppContext(root=rt)
        finally:
            holder.pop("rt", None)
            rt.close()

    mcp = _StrictMCPServer(
        name="tapas-mcp",
        title="TAPAS-MCP",
        instructions=instructions,
        version=__version__,
        lifespan=lifespan,
        request_state_security=_request_state_security(settings),
        middleware=[_OwnerMiddleware()],
    )
    # the size caps the `code` / `*_pddl` arguments publish as maxLength (server/_schemas.py: cap)
    mcp.size_caps = {"max_code_bytes": settings.max_code_bytes, "max_pddl_bytes": settings.max_pddl_bytes}
    _register_resources(mcp, holder)
    prompts.register(mcp, RESOURCE_ROOT / "prompts" / "mcp", RESOURCE_ROOT / "examples",
                     lambda: [w.id for w in current().store.list(limit=100)] if "rt" in holder else [])

    def register_tools() -> None:
        # lazy: the tools load ops, agents, llm (~400 ms): registered after the handshake (lazy_tools)
        from tapas_mcp.server import (tools_agents, tools_domains, tools_execute, tools_memory, tools_model,
                                      tools_translate, tools_workspaces, tools_world)

        tools_model.register(mcp, current)
        tools_agents.register(mcp, current)
        tools_translate.register(mcp, current)
        tools_world.register(mcp, lambda: current().worlds)
        tools_execute.register(mcp, current)
        tools_memory.register(mcp, current)
        tools_workspaces.register(mcp, current)
        tools_domains.register(mcp, current)
        compact_server(mcp)

    if lazy_tools:
        tools_ready = mcp.defer_tools(register_tools)
    else:
        register_tools()
        tools_ready = None
    return mcp


# --------------------------------------------------------------------------------------------
# resources


def _resource_text(rt: Runtime, workspace: str, name: str) -> str:
    store = rt.store
    try:
        store.get(workspace)
    except TapasError as exc:  # unknown or malformed id: -32602 (invalid params), not "internal error"
        raise ResourceNotFoundError(exc.message) from None
    kinds = {"domain.py": "domain", "initial_state.py": "initial_state", "goal.py": "goal"}
    if name in kinds:
        art = store.artifact(workspace, kinds[name])
        if art is None:
            raise ResourceError(f"workspace {workspace} has no {kinds[name]} code yet")
        return art.text
    if name in ("domain.pddl", "problem.pddl"):
        versions = store.current_versions(workspace)
        if "domain" in versions:
            build = store.latest_build(workspace)
            key = "domain_pddl" if name == "domain.pddl" else "problem_pddl"
            text = build.build.get(key) if build else None
            if not text:
                raise ResourceError(f"workspace {workspace} has no {name} yet (its code has not built to that stage)")
            return text
        art = store.artifact(workspace, "domain_pddl" if name == "domain.pddl" else "problem_pddl")
        if art is None:
            raise ResourceError(f"workspace {workspace} has no {name}")
        return art.text
    if name == "plan":
        plan = store.latest_plan(workspace)
        if plan is None:
            raise ResourceError(f"workspace {workspace} has no plan yet: call solve")
        res = plan.result.model_dump(mode="json")
        lines = [f"; status: {res.get('status')}  planner: {res.get('planner')}  "
                 f"valid: {(res.get('validation') or {}).get('valid')}"]
        lines += ["(" + " ".join([s["action"], *s.get("args", [])]) + ")" for s in res.get("plan", [])]
        return "\n".join(lines) + "\n"
    if name == "history":
        return json.dumps([v.model_dump(mode="json") for v in store.history(workspace)], indent=1)
    if name == "calls":
        return json.dumps([c.model_dump(mode="json") for c in store.calls(workspace, 200)], indent=1)
    raise ResourceError(f"unknown resource {name!r}")  # pragma: no cover - templates are fixed


def _register_resources(mcp: MCPServer, holder: dict[str, Runtime]) -> None:
    def current() -> Runtime:
        try:
            return holder["rt"].for_owner(_OWNER.get())
        except KeyError:
            raise ResourceError("the server is not running") from None

    @mcp.resource("tapas://workspaces", name="workspaces", mime_type="application/json",
                  description="all workspaces (id, title, timestamps)")
    async def list_workspaces() -> str:
        return json.dumps([w.model_dump(mode="json") for w in current().store.list(limit=500)], indent=1)

    def make(name: str, mime: str, description: str) -> None:
        uri = "tapas://workspaces/{workspace}/" + name

        async def read(workspace: str) -> str:
            return _resource_text(current(), workspace, name)

        read.__name__ = "read_" + name.replace(".", "_")
        mcp.resource(uri, name=name, mime_type=mime, description=description)(read)

    make("domain.py", "text/x-python", "current domain code (UP Python)")
    make("initial_state.py", "text/x-python", "current initial-state code (UP Python)")
    make("goal.py", "text/x-python", "current goal code (UP Python)")
    make("domain.pddl", "text/plain", "domain PDDL of the current model")
    make("problem.pddl", "text/plain", "problem PDDL of the current model")
    make("plan", "text/plain", "the last plan (PDDL action syntax) with its status")
    make("history", "application/json", "every version of every artifact, with author, reason and diff")
    make("calls", "application/json", "log of tool calls on this workspace")

    @mcp.resource("tapas://domains", name="domains", mime_type="application/json",
                  description="shared domains: name, kind, head (newest accepted version), counts")
    async def list_domains() -> str:
        return json.dumps([d.model_dump(mode="json") for d in current().store.domains()], indent=1)

    @mcp.resource("tapas://domains/{name}", name="domain versions", mime_type="application/json",
                  description="a shared domain: the head's text, the workspaces on it, and every version with "
                              "origin workspace, author, reason, base, diff, status and checks")
    async def read_domain(name: str) -> str:
        store = current().store
        try:
            versions = store.domain_versions(name)
            head = store.domain_version(name)
        except TapasError as exc:
            raise ResourceNotFoundError(exc.message) from None
        return json.dumps({"name": name, "head": head.version, "head_text": head.text,
                           "workspaces": [{"workspace": w, **link.model_dump()} for w, link in store.domain_users(name)],
                           "versions": [v.model_dump(mode="json", exclude={"text"}) for v in versions]}, indent=1)

    @mcp.resource("tapas://workspaces/{workspace}/storyboard.png", name="storyboard.png", mime_type="image/png",
                  description="storyboard of the last plan execution (key steps in the world, captioned)")
    async def read_storyboard_png(workspace: str) -> bytes:
        from tapas_mcp.ops.storyboard import load_storyboard  # lazy: storyboard loads numpy (~150 ms)

        try:
            return load_storyboard(current(), workspace)
        except TapasError as exc:
            raise ResourceError(exc.message) from None

    for example in ("domain.py", "initial_state.py", "goal.py"):

        def add(example: str = example) -> None:
            async def read_example() -> str:
                path = RESOURCE_ROOT / "examples" / example
                try:
                    return path.read_text(encoding="utf-8")
                except OSError:
                    raise ResourceError(f"example {example} is not installed") from None

            read_example.__name__ = "example_" + example.replace(".", "_")
            mcp.resource(f"tapas://examples/{example}", name=f"example {example}", mime_type="text/x-python",
                         description="a generic UP example (client-authored mode conventions)")(read_example)

        add()
