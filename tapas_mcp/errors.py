"""Error hierarchy shared by every layer.

Two families, after pydantic-ai's ``ModelRetry`` / terminal failures:

* :class:`FeedbackError` - the *input* (generated code, PDDL, arguments) is wrong; the message is
  written for an LLM or a user to fix it and try again.
* :class:`TapasError` subclasses that are not feedback - the operation cannot succeed as asked
  (missing workspace, sandbox unavailable, planner crashed, ...).

Every error carries a stable machine ``code``, a human/LLM readable ``message``, an optional
``hint`` (what to do instead) and optional structured ``details``. ``to_info()`` turns it into the
pydantic :class:`tapas_mcp.results.ErrorInfo` returned by tools: errors are data, never crashes.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "TapasError",
    "FeedbackError",
    "InvalidInput",
    "CodeRejected",
    "PDDLError",
    "NotFound",
    "Conflict",
    "SandboxUnavailable",
    "JobFailed",
    "JobTimeout",
    "Busy",
    "ConfigError",
]


class TapasError(Exception):
    """Base class. ``code`` is stable and documented; ``message`` is for people and LLMs."""

    code: str = "error"
    retryable: bool = False

    def __init__(
        self,
        message: str,
        *,
        code: str | None = None,
        hint: str | None = None,
        details: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code
        self.hint = hint
        self.details = details or {}

    def to_info(self):  # -> results.ErrorInfo (import kept local: results imports nothing from here)
        from tapas_mcp.results import ErrorInfo

        return ErrorInfo(code=self.code, message=self.message, hint=self.hint, details=self.details)

    def __str__(self) -> str:  # pragma: no cover - trivial
        return f"[{self.code}] {self.message}" + (f" (hint: {self.hint})" if self.hint else "")


class FeedbackError(TapasError):
    """The input is wrong in a way its author can fix; retry with the feedback."""

    code = "invalid"
    retryable = True


class InvalidInput(FeedbackError):
    code = "invalid_input"


class CodeRejected(FeedbackError):
    """Generated code failed the AST gate, the sandboxed run or the structural checks."""

    code = "code_rejected"


class PDDLError(FeedbackError):
    code = "pddl_error"


class NotFound(TapasError):
    code = "not_found"


class Conflict(TapasError):
    """Optimistic concurrency: the version the caller based its change on is no longer current."""

    code = "conflict"
    retryable = True


class SandboxUnavailable(TapasError):
    """A protection layer the configuration requires is missing: fail closed."""

    code = "sandbox_unavailable"


class JobFailed(TapasError):
    code = "job_failed"


class JobTimeout(TapasError):
    code = "timeout"


class Busy(TapasError):
    code = "busy"
    retryable = True


class ConfigError(TapasError):
    code = "config_error"
