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
* ``--stateless`` / ``TAPAS_HTTP_STATELESS``: the SDK's stateless streamable HTTP (no sessions), for
  replicas over one shared store; it requires ``TAPAS_HTTP_STATE_KEY`` (:func:`require_state_key`),
  the key every replica seals and opens MRTR request states with.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from tapas_mcp.errors import ConfigError

if TYPE_CHECKING:
    from mcp.server import MCPServer
    from mcp.server.transport_security import TransportSecuritySettings

__all__ = ["is_loopback", "require_token", "require_state_key", "security_settings", "http_app", "mcp_url", "serve_http"]

log = logging.getLogger(__name__)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def require_token(host: str, token: str | None) -> None:
    """Refuse (:class:`~tapas_mcp.errors.ConfigError`) to serve a non-loopback ``host`` without a token."""
    if not is_loopback(host) and not token:
        raise ConfigError(
            f"refusing to serve HTTP on the non-loopback address {host} without a bearer token",
            hint="set TAPAS_HTTP_TOKEN (or --token), or bind to 127.0.0.1",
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
    from mcp.server.transport_security import TransportSecuritySettings

    names = ["127.0.0.1", "localhost", "::1"]
    if not is_loopback(host) and host.strip("[]") not in ("0.0.0.0", "::"):
        names.append(host)
    names += [h for h in allowed_hosts if h not in names]
    hosts = [_hostport(h, port) for h in names]
    origins = [f"http://{h}" for h in hosts] + list(extra_origins or [])
    return TransportSecuritySettings(enable_dns_rebinding_protection=True, allowed_hosts=hosts, allowed_origins=origins)


class _BearerAuth:
    """Minimal ASGI guard: constant-time bearer token check on every HTTP request."""

    def __init__(self, app, token: str) -> None:
        self.app = app
        self.expected = f"Bearer {token}".encode()

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            got = dict(scope.get("headers") or []).get(b"authorization", b"")
            if not hmac.compare_digest(got, self.expected):
                await send({"type": "http.response.start", "status": 401,
                            "headers": [(b"content-type", b"application/json"), (b"www-authenticate", b"Bearer")]})
                await send({"type": "http.response.body",
                            "body": b'{"error":{"code":"unauthorized","message":"missing or wrong bearer token"}}'})
                return
        await self.app(scope, receive, send)


def http_app(server: MCPServer, host: str, port: int, token: str | None = None, *,
             max_body_bytes: int = 4 * 1024 * 1024, allowed_hosts: tuple[str, ...] | list[str] = (),
             stateless: bool = False):
    """The ASGI app; ``stateless`` (setting ``http_stateless``): no MCP sessions, each request
    stands alone, so any replica over the same store answers it."""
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


def serve_http(server: MCPServer, host: str, port: int, token: str | None = None, *,
               announce: Callable[[str], None] | None = None, allowed_hosts: tuple[str, ...] | list[str] = (),
               stateless: bool = False) -> None:
    """Serve until interrupted; ``announce(url)`` runs once the socket listens (the CLI prints it)."""
    import uvicorn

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
