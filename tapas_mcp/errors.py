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

import functools
import sys
from dataclasses import dataclass
from importlib import metadata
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
    "FailureOrigin",
    "failure_origin",
    "internal_error",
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

    def to_info(self):  # -> results.ErrorInfo
        from tapas_mcp.results import ErrorInfo  # lazy: results loads pydantic (~100 ms); errors stays light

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


# -- unexpected exceptions ----------------------------------------------------------------------

MAX_INTERNAL_MESSAGE = 400  # characters of an internal_error message (the exception's text is cut first)


@dataclass(frozen=True)
class FailureOrigin:
    """Where an unexpected exception arose: the TAPAS component (the ``tapas_mcp`` subpackage of the
    innermost project frame, e.g. ``memory``) and the third-party distribution whose code raised it
    (innermost frame outside ``tapas_mcp`` and the standard library, e.g. ``tokenizers`` ``1.0.0``)."""

    component: str | None = None
    package: str | None = None
    version: str | None = None


@functools.lru_cache(maxsize=1)
def _distributions() -> dict[str, list[str]]:
    try:
        return metadata.packages_distributions()
    except Exception:  # pragma: no cover - broken metadata of some installed distribution
        return {}


def _distribution_of(module: str | None) -> tuple[str, str] | None:
    """(distribution, version) that installs the module ``module``, or None (the project, stdlib, unknown)."""
    top = (module or "").split(".")[0]
    if not top or top == "tapas_mcp" or top in sys.stdlib_module_names:
        return None
    for dist in _distributions().get(top, ()):
        try:
            return dist, metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return None


def failure_origin(exc: BaseException) -> FailureOrigin:
    """Analyse ``exc``'s traceback (see :class:`FailureOrigin`). A C extension leaves no frame of its
    own: an ``AttributeError`` then names the package of the object that lacked the attribute (e.g.
    ``Tokenizer.no_padding`` on tokenizers 1.x)."""
    modules: list[str] = []
    tb = exc.__traceback__
    while tb is not None:  # outermost first
        modules.append(str(tb.tb_frame.f_globals.get("__name__") or ""))
        tb = tb.tb_next
    project = [i for i, m in enumerate(modules) if m == "tapas_mcp" or m.startswith("tapas_mcp.")]
    component = None
    if project:
        parts = modules[project[-1]].split(".")
        component = parts[1] if len(parts) > 1 else "tapas_mcp"
    inner = modules[project[-1] + 1:] if project else modules
    candidates = [type(exc.obj).__module__] if isinstance(exc, AttributeError) and getattr(exc, "obj", None) is not None else []
    for module in reversed(inner):
        candidates.append(module)
    for module in candidates:
        found = _distribution_of(module)
        if found:
            return FailureOrigin(component, *found)
    return FailureOrigin(component)


def internal_error(where: str, exc: BaseException) -> TapasError:
    """``exc``, which nothing expected, as a structured ``internal_error`` for ``where`` (a tool name):
    the message names the component and the dependency it came from (``internal error in store_memory:
    memory: tokenizers 1.0.0: AttributeError: ...``, at most :data:`MAX_INTERNAL_MESSAGE` characters)
    and the hint says what to do; ``details`` has the same facts as fields."""
    origin = failure_origin(exc)
    dep = f"{origin.package} {origin.version}" if origin.package else None
    head = ": ".join(x for x in (f"internal error in {where}", origin.component, dep, type(exc).__name__) if x)
    text = " ".join(str(exc).split())
    room = MAX_INTERNAL_MESSAGE - len(head) - 2
    if text and room > 20:
        head += ": " + (text if len(text) <= room else text[: room - 1] + "\u2026")
    if dep:
        hint = (f"a failure inside the dependency {dep}: check its version against requirements.lock "
                f"(pip show {origin.package}), reinstall the tested set (pip install -r requirements.lock, "
                "see docs/DEPENDENCIES.md), and report it with the server's log (stderr) if it persists")
    else:
        hint = ("an unexpected failure in TAPAS itself: report it with the tool's arguments and the server's "
                "log (stderr); reinstalling from requirements.lock rules out a mismatched dependency")
    details = {"exception": type(exc).__name__, "component": origin.component, "package": origin.package,
               "version": origin.version}
    return TapasError(head, code="internal_error", hint=hint, details={k: v for k, v in details.items() if v})
