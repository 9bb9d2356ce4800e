"""Streamable-HTTP transport with explicit transport security.

* Loopback binds (127.0.0.1, ::1, localhost): DNS-rebinding protection with an explicit Host and
  Origin allowlist (bad Host -> 421, hostile Origin -> 403), body limit (413).
* Any other bind address requires a bearer token (``TAPAS_HTTP_TOKEN`` or ``--token``): the server
  refuses to start without one (:func:`require_token`, which the CLI calls before it imports
  ``mcp``: this module imports it only when it builds the app), and every request must carry
  ``Authorization: Bearer <token>``.
* Clients may name the server by the loopback names, the bind address, or a name listed in the
  setting ``http_allowed_hosts`` / ``--allowed-host`` (needed behind a wildcard bind such as
  ``0.0.0.0``, which no client puts in a URL).
* Per-client tokens (``TAPAS_HTTP_TOKENS=PATH`` / ``--tokens PATH``, :func:`load_tokens`): each
  client has its own token, mapped to an *owner*; the owner travels with the request (ASGI scope key
  :data:`OWNER_SCOPE_KEY`, :func:`request_owner`) to the tools, which see only that owner's
  workspaces. The shared token (if also set) and unauthenticated loopback serving are the default
  owner's, as stdio is.
* ``--stateless`` / ``TAPAS_HTTP_STATELESS``: the SDK's stateless streamable HTTP (no sessions), for
  replicas over one shared store; it requires ``TAPAS_HTTP_STATE_KEY`` (:func:`require_state_key`),
  the key every replica seals and opens MRTR request states with.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import os
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from tapas_mcp.config import DEFAULT_OWNER, OWNER_RE
from tapas_mcp.errors import ConfigError

if TYPE_CHECKING:
    from mcp.server import MCPServer
    from mcp.server.transport_security import TransportSecuritySettings

__all__ = ["is_loopback", "require_token", "require_state_key", "security_settings", "http_app", "mcp_url", "serve_http",
           "load_tokens", "token_owners", "request_owner", "OWNER_SCOPE_KEY", "DEFAULT_OWNER", "MIN_TOKEN_BYTES"]

log = logging.getLogger(__name__)

#: the ASGI scope key :class:`_BearerAuth` puts the authenticated owner under
OWNER_SCOPE_KEY = "tapas.owner"
MIN_TOKEN_BYTES = 32
MAX_TOKENS_FILE_BYTES = 1_000_000


def _owner_problem(owner: object) -> str | None:
    """Why ``owner`` is not an owner name (:data:`~tapas_mcp.config.OWNER_RE`), or None."""
    if not isinstance(owner, str) or not OWNER_RE.fullmatch(owner):
        return (f"the owner name {str(owner)[:64]!r} is not letters, digits and _ . @ - (at most 64, starting "
                "with a letter or digit)")
    return None


def load_tokens(path: str | os.PathLike[str]) -> dict[str, str]:
    """``{token: owner}`` from a tokens file: lines ``owner token`` (``#`` comments and blank lines
    ignored), or one JSON object ``{"owner": "token" | ["token", ...]}``. Every problem is a
    :class:`ConfigError` naming the file and the line (or JSON entry), never echoing a token: an
    unreadable or empty file, a malformed line, a bad owner name, a token shorter than
    :data:`MIN_TOKEN_BYTES` bytes or with spaces, a token given twice."""
    where = str(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_TOKENS_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read the tokens file {where}: {exc.strerror or exc}",
                          hint="TAPAS_HTTP_TOKENS (or --tokens) names a file of 'owner token' lines") from None
    if len(raw) > MAX_TOKENS_FILE_BYTES:
        raise ConfigError(f"the tokens file {where} is larger than {MAX_TOKENS_FILE_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"the tokens file {where} is not UTF-8") from None
    entries: list[tuple[str, object, object]] = []  # (where in the file, owner, token)
    if text.lstrip().startswith(("{", "[")):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"the tokens file {where} is not valid JSON (line {exc.lineno}, column {exc.colno})",
                              hint='a JSON tokens file is one object {"owner": "token", ...}') from None
        if not isinstance(data, dict):
            raise ConfigError(f"the tokens file {where} is JSON but not an object",
                              hint='a JSON tokens file is one object {"owner": "token", ...}')
        for owner, value in data.items():
            for i, token in enumerate(value if isinstance(value, list) else [value]):
                entries.append((f"entry {owner[:64]!r}" + (f"[{i}]" if isinstance(value, list) else ""), owner, token))
    else:
        for number, line in enumerate(text.splitlines(), 1):
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                continue
            parts = stripped.split()
            if len(parts) != 2:
                raise ConfigError(f"{where} line {number}: expected 'owner token' (two fields), got {len(parts)}",
                                  hint="one client per line: an owner name, a space, its token")
            entries.append((f"line {number}", parts[0], parts[1]))
    out: dict[str, str] = {}
    for at, owner, token in entries:
        problem = _owner_problem(owner)
        if problem:
            raise ConfigError(f"{where} {at}: {problem}")
        if not isinstance(token, str) or len(token.encode("utf-8")) < MIN_TOKEN_BYTES or any(c.isspace() for c in token):
            raise ConfigError(f"{where} {at}: the token of owner {owner!r} is not a string of at least "
                              f"{MIN_TOKEN_BYTES} bytes without spaces",
                              hint="python3 -c 'import secrets; print(secrets.token_urlsafe(32))'")
        if token in out:
            raise ConfigError(f"{where} {at}: the token of owner {owner!r} is also the token of owner {out[token]!r}",
                              hint="every client needs its own token")
        out[token] = owner
    if not out:
        raise ConfigError(f"the tokens file {where} names no token", hint="add lines 'owner token'")
    return out


def token_owners(token: str | None, tokens_file: str | os.PathLike[str] | None) -> dict[str, str]:
    """``{token: owner}`` of the shared ``token`` (the default owner's) and of ``tokens_file``."""
    owners = load_tokens(tokens_file) if tokens_file else {}
    if token:
        if token in owners and owners[token] != DEFAULT_OWNER:
            raise ConfigError(f"the shared bearer token is also the token of owner {owners[token]!r} in {tokens_file}",
                              hint="every client needs its own token")
        owners[token] = DEFAULT_OWNER
    return owners


def request_owner(request: Any) -> str:
    """The owner an HTTP request authenticated as (:data:`DEFAULT_OWNER` without a request, e.g.
    stdio, or without a token)."""
    scope = getattr(request, "scope", None)
    owner = scope.get(OWNER_SCOPE_KEY) if isinstance(scope, Mapping) else None
    return owner if isinstance(owner, str) else DEFAULT_OWNER


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def require_token(host: str, token: str | Mapping[str, str] | None) -> None:
    """Refuse (:class:`~tapas_mcp.errors.ConfigError`) to serve a non-loopback ``host`` without a
    token (``token``: the shared one, or the ``{token: owner}`` of :func:`token_owners`)."""
    if not is_loopback(host) and not token:
        raise ConfigError(
            f"refusing to serve HTTP on the non-loopback address {host} without a bearer token",
            hint="set TAPAS_HTTP_TOKEN (or --token) or a tokens file TAPAS_HTTP_TOKENS (or --tokens), "
                 "or bind to 127.0.0.1",
        )


def require_state_key(stateless: bool, state_key: str | None) -> None:
    """Refuse (:class:`~tapas_mcp.errors.ConfigError`) stateless serving without a shared state key:
    another replica could not open the sealed request state of a question this one asked."""
    if stateless and not state_key:
        raise ConfigError(
            "refusing to serve stateless HTTP without a shared request-state key",
            hint="set TAPAS_HTTP_STATE_KEY to the same secret on every replica "
                 "(e.g. python3 -c 'import secrets; print(secrets.token_urlsafe(32))')",
        )


def _hostport(host: str, port: int) -> str:
    host = host.strip()
    return f"[{host}]:{port}" if ":" in host and not host.startswith("[") else f"{host}:{port}"


def security_settings(host: str, port: int, extra_origins: list[str] | None = None,
                      allowed_hosts: tuple[str, ...] | list[str] = ()) -> TransportSecuritySettings:
    """Host and Origin allowlists: the loopback names, the bind address (unless a wildcard) and
    ``allowed_hosts`` (setting ``http_allowed_hosts`` / ``--allowed-host``: the names clients put in
    the URL, e.g. the machine's name and address behind a ``0.0.0.0`` bind)."""
    # lazy: the mcp SDK; the CLI imports this module to refuse a bad token before loading it
    from mcp.server.transport_security import TransportSecuritySettings

    names = ["127.0.0.1", "localhost", "::1"]
    if not is_loopback(host) and host.strip("[]") not in ("0.0.0.0", "::"):
        names.append(host)
    names += [h for h in allowed_hosts if h not in names]
    hosts = [_hostport(h, port) for h in names]
    origins = [f"http://{h}" for h in hosts] + list(extra_origins or [])
    return TransportSecuritySettings(enable_dns_rebinding_protection=True, allowed_hosts=hosts, allowed_origins=origins)


class _BearerAuth:
    """Minimal ASGI guard: constant-time bearer token check on every HTTP request; the owner of the
    token goes into the request's scope (:data:`OWNER_SCOPE_KEY`)."""

    def __init__(self, app, tokens: str | Mapping[str, str]) -> None:
        self.app = app
        owners = {tokens: DEFAULT_OWNER} if isinstance(tokens, str) else dict(tokens)
        self.expected = [(f"Bearer {t}".encode(), owner) for t, owner in owners.items()]

    def owner(self, got: bytes) -> str | None:
        """The owner of the header value ``got`` (every token is compared, in constant time each)."""
        found = None
        for expected, owner in self.expected:
            if hmac.compare_digest(got, expected):
                found = owner
        return found

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            got = dict(scope.get("headers") or []).get(b"authorization", b"")
            owner = self.owner(got)
            if owner is None:
                await send({"type": "http.response.start", "status": 401,
                            "headers": [(b"content-type", b"application/json"), (b"www-authenticate", b"Bearer")]})
                await send({"type": "http.response.body",
                            "body": b'{"error":{"code":"unauthorized","message":"missing or wrong bearer token"}}'})
                return
            scope = {**scope, OWNER_SCOPE_KEY: owner}
        elif scope["type"] == "websocket":  # not served; never with another client's owner
            scope = {**scope, OWNER_SCOPE_KEY: None}
        await self.app(scope, receive, send)


def http_app(server: MCPServer, host: str, port: int, token: str | Mapping[str, str] | None = None, *,
             max_body_bytes: int = 4 * 1024 * 1024, allowed_hosts: tuple[str, ...] | list[str] = (),
             stateless: bool = False):
    """The ASGI app; ``token``: the shared bearer token or ``{token: owner}`` (:func:`token_owners`);
    ``stateless`` (setting ``http_stateless``): no MCP sessions, each request stands alone, so any
    replica over the same store answers it."""
    require_token(host, token)
    app = server.streamable_http_app(
        host=host, transport_security=security_settings(host, port, allowed_hosts=allowed_hosts),
        max_request_body_size=max_body_bytes, stateless_http=stateless,
    )
    return _BearerAuth(app, token) if token else app


def mcp_url(host: str, port: int) -> str:
    """The endpoint URL clients connect to (IPv6 literals in brackets)."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{port}/mcp"


def serve_http(server: MCPServer, host: str, port: int, token: str | Mapping[str, str] | None = None, *,
               announce: Callable[[str], None] | None = None, allowed_hosts: tuple[str, ...] | list[str] = (),
               stateless: bool = False) -> None:
    """Serve until interrupted; ``announce(url)`` runs once the socket listens (the CLI prints it)."""
    import uvicorn  # lazy: HTTP serving only

    app = http_app(server, host, port, token, allowed_hosts=allowed_hosts, stateless=stateless)
    url = mcp_url(host, port)

    class _Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            await super().startup(sockets)
            if self.started:
                log.info("serving MCP over streamable HTTP on %s", url)
                if announce is not None:
                    announce(url)

    _Server(uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="on")).run()
