"""Shared HTTP machinery for the real backends: retries, timeouts, error mapping, redaction.

* Retries (bounded by :class:`RetryPolicy`) on 408/425/429/5xx/529, timeouts and connection
  errors, with exponential backoff + jitter; ``Retry-After`` (seconds or an HTTP date) and
  ``retry-after-ms`` are honoured, but never beyond the total wait budget.
* ``timeout_s`` bounds each read and the whole response (a server that trickles bytes forever
  is cut off once the deadline passes).
* Terminal errors are :mod:`tapas_mcp.llm.exceptions` classes; the API key is redacted from
  every message, detail and log line.
"""

from __future__ import annotations

import asyncio
import email.utils
import json
import logging
import random
import re
import threading
import time
from dataclasses import dataclass
from datetime import timezone
from typing import Any, Callable, Mapping

import httpx

from tapas_mcp.errors import ConfigError
from tapas_mcp.llm.exceptions import (
    LLMAuthError,
    LLMBadRequest,
    LLMBadResponse,
    LLMError,
    LLMModelNotFound,
    LLMTimeout,
    LLMUnavailable,
)
from tapas_mcp.llm.types import LLMRequest, LLMResponse

__all__ = ["RetryPolicy", "HTTPBackend", "parse_retry_after", "redact", "bad_response", "RETRYABLE_STATUS"]

log = logging.getLogger("tapas_mcp.llm")

RETRYABLE_STATUS = frozenset({408, 425, 429, 500, 502, 503, 504, 529})
MAX_RESPONSE_BYTES = 32 * 1024 * 1024
_MODEL_MISSING = re.compile(
    r"model[^.]{0,80}(not found|does not exist|doesn't exist|not exist|unknown|not available)|"
    r"unknown model|no such model|model_not_found|DeploymentNotFound|not_found_error",
    re.IGNORECASE,
)
_TOOLS_UNSUPPORTED = re.compile(
    r"(does not|doesn't|do not|not) support(s|ed)? (function|tool)|(tool|function)s?[^.]{0,40}(not supported|unsupported)|"
    r"enable-auto-tool-choice|tools? param[^.]{0,40}requires|--jinja",
    re.IGNORECASE,
)
_KEYLIKE = re.compile(r"\b(sk|key|pk)-[A-Za-z0-9_\-]{12,}")
_USERINFO = re.compile(r"://[^/@\s]+@")


def redact(text: str, secrets: tuple[str, ...] = ()) -> str:
    """Remove every secret, URL credentials (``user:pass@``) and anything shaped like an
    ``sk-...`` key from ``text``."""
    for s in secrets:
        if s:
            text = text.replace(s, "***")
    text = _USERINFO.sub("://***@", text)
    return _KEYLIKE.sub(lambda m: m.group(1) + "-***", text)


def parse_retry_after(headers: Mapping[str, str], now: float | None = None) -> float | None:
    """Seconds to wait from ``retry-after-ms`` or ``Retry-After`` (delta seconds or HTTP date)."""
    raw_ms = headers.get("retry-after-ms")
    if raw_ms:
        try:
            return max(0.0, float(raw_ms) / 1000.0)
        except ValueError:
            pass
    raw = headers.get("retry-after")
    if not raw:
        return None
    raw = raw.strip()
    try:
        return max(0.0, float(raw))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(raw)
    except (TypeError, ValueError, IndexError):
        return None
    if when is None:
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    now_ts = time.time() if now is None else now
    return max(0.0, when.timestamp() - now_ts)


@dataclass(frozen=True)
class RetryPolicy:
    """Bounded retries: at most ``max_retries`` extra attempts and ``max_total_wait_s`` of sleeping."""

    max_retries: int = 3
    base_delay_s: float = 0.5
    max_delay_s: float = 30.0
    max_total_wait_s: float = 60.0
    jitter: float = 0.5  # fraction of each backoff delay that is randomised

    def backoff(self, retry_index: int, rng: random.Random | None = None) -> float:
        """Delay before retry number ``retry_index`` (0-based): exponential, capped, jittered."""
        d = min(self.max_delay_s, self.base_delay_s * (2**retry_index))
        r = (rng or random).uniform(0.0, d * self.jitter)
        return d * (1.0 - self.jitter) + r


class _Retry(Exception):
    def __init__(self, reason: str, *, retry_after: float | None = None, timeout: bool = False, status: int | None = None):
        super().__init__(reason)
        self.reason = reason
        self.retry_after = retry_after
        self.timeout = timeout
        self.status = status


class _Deadline(Exception):
    pass


def _error_fields(data: Any, text: str) -> tuple[str, str | None]:
    """(message, provider error code/type) from OpenAI / Azure / Anthropic / Ollama error bodies."""
    if isinstance(data, dict):
        err = data.get("error", data)
        if isinstance(err, dict):
            msg = err.get("message") or err.get("detail") or json.dumps(err)[:500]
            code = err.get("code") or err.get("type")
            return str(msg), (str(code) if code is not None else None)
        if isinstance(err, str):
            return err, None
    return (text.strip()[:500] or "(empty body)"), None


class HTTPBackend:
    """Base of the HTTP backends. Subclasses define :meth:`_url`, :meth:`_auth_headers` and
    :meth:`_prepare` (request -> JSON body + a parser of the provider's JSON reply)."""

    provider = "http"

    def __init__(
        self,
        *,
        model: str,
        base_url: str,
        api_key: str | None = None,
        timeout_s: float = 120.0,
        retry: RetryPolicy | None = None,
        default_max_tokens: int | None = None,
        temperature: float = 0.0,
        transport: httpx.BaseTransport | None = None,
        async_transport: httpx.AsyncBaseTransport | None = None,
        extra_headers: Mapping[str, str] | None = None,
        rng: random.Random | None = None,
        trust_env: bool = True,
    ) -> None:
        if not model:
            raise ValueError("model is required")
        self.model = model
        self.base_url = base_url.rstrip("/")
        self._api_key = api_key or None
        self.timeout_s = float(timeout_s)
        self.retry = retry or RetryPolicy()
        self.default_max_tokens = default_max_tokens
        self.temperature = float(temperature)
        self._transport = transport
        self._async_transport = async_transport
        self._extra_headers = dict(extra_headers or {})
        self._rng = rng or random.Random()
        self._trust_env = trust_env  # honour HTTPS_PROXY / NO_PROXY / SSL_CERT_FILE
        self._client: httpx.Client | None = None
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(model={self.model!r}, base_url={self._redact(self.base_url)!r})"

    # -- hooks ------------------------------------------------------------------------------
    def _url(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def _auth_headers(self) -> dict[str, str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self, request: LLMRequest) -> tuple[dict, Callable[[dict], LLMResponse]]:  # pragma: no cover
        raise NotImplementedError

    def _auth_hint(self) -> str:
        return "set TAPAS_LLM_API_KEY (or TAPAS_LLM_<AGENT>_API_KEY) to a valid key for this provider"

    # -- helpers ----------------------------------------------------------------------------
    def _temperature(self, request: LLMRequest) -> float:
        return self.temperature if request.temperature is None else request.temperature

    def _redact(self, text: str) -> str:
        return redact(text, (self._api_key,) if self._api_key else ())

    def _details(self, **extra: Any) -> dict[str, Any]:
        d = {"provider": self.provider, "model": self.model, "base_url": self._redact(self.base_url)}
        d.update({k: v for k, v in extra.items() if v is not None})
        return d

    def _headers(self) -> dict[str, str]:
        h = {"Content-Type": "application/json", "Accept": "application/json"}
        h.update(self._extra_headers)
        h.update(self._auth_headers())
        return h

    def _httpx_timeout(self) -> httpx.Timeout:
        return httpx.Timeout(self.timeout_s, connect=min(10.0, self.timeout_s))

    def _sync_client(self) -> httpx.Client:
        with self._lock:
            if self._client is None:
                self._client = httpx.Client(timeout=self._httpx_timeout(), transport=self._transport, trust_env=self._trust_env)
            return self._client

    def close(self) -> None:
        """Close the pooled sync HTTP client (async calls use a client per call). The backend
        stays usable: the next sync call opens a new client."""
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._client = None

    def __enter__(self) -> "HTTPBackend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort: do not leak sockets when a backend is dropped
        client = getattr(self, "_client", None)
        if client is not None:
            try:
                client.close()
            except Exception:  # pragma: no cover - interpreter shutdown
                pass

    # -- one attempt ------------------------------------------------------------------------
    def _post_sync(self, body: dict) -> tuple[int, httpx.Headers, bytes]:
        deadline = time.monotonic() + self.timeout_s
        with self._sync_client().stream("POST", self._url(), json=body, headers=self._headers()) as r:
            chunks: list[bytes] = []
            size = 0
            for chunk in r.iter_bytes():
                chunks.append(chunk)
                size += len(chunk)
                if size > MAX_RESPONSE_BYTES:
                    raise LLMBadResponse("response larger than 32 MB", details=self._details(status=r.status_code))
                if time.monotonic() > deadline:
                    raise _Deadline()
            return r.status_code, r.headers, b"".join(chunks)

    async def _post_async(self, client: httpx.AsyncClient, body: dict) -> tuple[int, httpx.Headers, bytes]:
        deadline = time.monotonic() + self.timeout_s
        async with client.stream("POST", self._url(), json=body, headers=self._headers()) as r:
            chunks: list[bytes] = []
            size = 0
            async for chunk in r.aiter_bytes():
                chunks.append(chunk)
                size += len(chunk)
                if size > MAX_RESPONSE_BYTES:
                    raise LLMBadResponse("response larger than 32 MB", details=self._details(status=r.status_code))
                if time.monotonic() > deadline:
                    raise _Deadline()
            return r.status_code, r.headers, b"".join(chunks)

    def _check(self, status: int, headers: httpx.Headers, content: bytes) -> dict:
        """Decode a reply: JSON dict on 2xx, else raise a terminal error or :class:`_Retry`."""
        text = content.decode("utf-8", errors="replace")
        try:
            data: Any = json.loads(text) if text.strip() else None
        except ValueError:
            data = None
        if 200 <= status < 300:
            if not isinstance(data, dict):
                raise LLMBadResponse(
                    f"{self.provider} returned malformed JSON (status {status}): {self._redact(text[:200])!r}",
                    hint="check that TAPAS_LLM_BASE_URL points at the provider's API root, not a web page",
                    details=self._details(status=status),
                )
            return data
        message, prov_code = _error_fields(data, text)
        message = self._redact(message)
        details = self._details(status=status, provider_code=prov_code)
        where = f"{self.provider} ({self._redact(self._url().split('?')[0])})"
        if status in (401, 403):
            raise LLMAuthError(f"{where} rejected the credentials (HTTP {status}): {message}", hint=self._auth_hint(), details=details)
        if status == 404 or (status in (400, 422) and _MODEL_MISSING.search(f"{message} {prov_code or ''}")):
            raise LLMModelNotFound(
                f"{where}: model {self.model!r} not found (HTTP {status}): {message}",
                hint="check TAPAS_LLM_MODEL (or TAPAS_LLM_<AGENT>_MODEL; for Azure the deployment name) "
                "and that TAPAS_LLM_BASE_URL is the API root (e.g. http://127.0.0.1:11434/v1)",
                details=details,
            )
        if status in RETRYABLE_STATUS or status >= 500:
            raise _Retry(f"HTTP {status}: {message}", retry_after=parse_retry_after(headers), status=status)
        if _TOOLS_UNSUPPORTED.search(message):
            details["tools_unsupported"] = True
        raise LLMBadRequest(f"{where} refused the request (HTTP {status}): {message}", details=details)

    def _wait_for(self, sig: _Retry, attempts: int, waited: float) -> float:
        """Seconds to sleep before the next attempt; raise the terminal error when out of budget."""
        pol = self.retry
        details = self._details(attempts=attempts, status=sig.status, last_error=self._redact(sig.reason))
        cls = LLMTimeout if sig.timeout else LLMUnavailable
        hint = (
            f"the server at {self._redact(self.base_url)} is not answering in time; raise TAPAS_LLM_TIMEOUT_S or check the server"
            if sig.timeout
            else "the provider is unreachable, rate-limited or failing; try again later, or raise TAPAS_LLM_MAX_RETRIES"
        )
        if attempts > pol.max_retries:
            raise cls(f"{self.provider} failed after {attempts} attempt(s): {self._redact(sig.reason)}", hint=hint, details=details)
        wait = sig.retry_after if sig.retry_after is not None else pol.backoff(attempts - 1, self._rng)
        if waited + wait > pol.max_total_wait_s:
            raise cls(
                f"{self.provider} failed ({self._redact(sig.reason)}); the next retry would wait {wait:.1f}s, beyond the "
                f"{pol.max_total_wait_s:.0f}s retry budget",
                hint=hint,
                details={**details, "retry_after_s": round(wait, 3)},
            )
        log.info("%s: %s; retry %d/%d in %.2fs", self.provider, self._redact(sig.reason), attempts, pol.max_retries, wait)
        return wait

    def _finish(self, resp: LLMResponse, t0: float, attempts: int) -> LLMResponse:
        resp.latency_s = round(time.monotonic() - t0, 6)
        resp.attempts = attempts
        log.debug(
            "%s %s: %d in / %d out tokens, %.2fs, %d attempt(s)",
            self.provider, resp.model, resp.usage.input_tokens, resp.usage.output_tokens, resp.latency_s, attempts,
        )
        return resp

    def _bad_url(self, exc: Exception) -> ConfigError:
        return ConfigError(
            f"invalid LLM URL {self._redact(self._url())!r}: {self._redact(str(exc))}",
            code="llm_config_invalid",
            hint="TAPAS_LLM_BASE_URL must be an http(s) URL such as http://127.0.0.1:11434/v1",
            details=self._details(),
        )

    def _send_error(self, exc: Exception) -> Exception:
        """Map an httpx failure: bad URL -> ConfigError, undecodable body -> LLMBadResponse,
        timeouts / connection errors -> :class:`_Retry`."""
        if isinstance(exc, (httpx.UnsupportedProtocol, httpx.InvalidURL)):
            return self._bad_url(exc)
        if isinstance(exc, httpx.DecodingError):
            return LLMBadResponse(f"cannot decode the {self.provider} response: {self._redact(str(exc))}", details=self._details())
        if isinstance(exc, (httpx.TimeoutException, _Deadline)):
            return _Retry(f"timed out after {self.timeout_s:g}s", timeout=True)
        return _Retry(f"connection error: {type(exc).__name__}: {exc}")

    # -- public -----------------------------------------------------------------------------
    def complete(self, request: LLMRequest) -> LLMResponse:
        """Blocking call with bounded retries."""
        body, parse = self._prepare(request)
        t0, attempts, waited = time.monotonic(), 0, 0.0
        while True:
            attempts += 1
            try:
                try:
                    status, headers, content = self._post_sync(body)
                except (httpx.HTTPError, httpx.InvalidURL, _Deadline) as exc:
                    raise self._send_error(exc) from None
                return self._finish(parse(self._check(status, headers, content)), t0, attempts)
            except _Retry as sig:
                wait = self._wait_for(sig, attempts, waited)
                time.sleep(wait)
                waited += wait

    async def acomplete(self, request: LLMRequest) -> LLMResponse:
        """Async call with bounded retries; cancelling the task aborts the request."""
        body, parse = self._prepare(request)
        t0, attempts, waited = time.monotonic(), 0, 0.0
        async with httpx.AsyncClient(timeout=self._httpx_timeout(), transport=self._async_transport, trust_env=self._trust_env) as client:
            while True:
                attempts += 1
                try:
                    try:
                        status, headers, content = await self._post_async(client, body)
                    except (httpx.HTTPError, httpx.InvalidURL, _Deadline) as exc:
                        raise self._send_error(exc) from None
                    return self._finish(parse(self._check(status, headers, content)), t0, attempts)
                except _Retry as sig:
                    wait = self._wait_for(sig, attempts, waited)
                    await asyncio.sleep(wait)
                    waited += wait


def bad_response(backend: HTTPBackend, message: str, *, hint: str | None = None, **details: Any) -> LLMError:
    """An :class:`LLMBadResponse` with the backend's details (for parsers)."""
    return LLMBadResponse(backend._redact(message), hint=hint, details=backend._details(**details))
