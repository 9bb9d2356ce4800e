"""LLM errors: terminal, structured subclasses of :class:`tapas_mcp.errors.TapasError`.

=========================  ==========================  ===============================================
class                      code                        when
=========================  ==========================  ===============================================
LLMAuthError               ``llm_auth``                401 / 403: key missing, wrong or not allowed
LLMModelNotFound           ``llm_model_not_found``     404, or the provider says the model is unknown
LLMBadRequest              ``llm_bad_request``         other 4xx (context too long, bad parameter, ...)
LLMBadResponse             ``llm_bad_response``        malformed JSON, missing fields, truncated
                                                       tool-call arguments, unknown tool name
LLMUnavailable             ``llm_unavailable``         429 / 5xx / connection errors after retries
LLMTimeout                 ``llm_timeout``             timeouts after retries (an LLMUnavailable)
LLMScriptExhausted         ``llm_script_exhausted``    the scripted test backend ran out of replies
=========================  ==========================  ===============================================

Messages never contain the API key (backends redact it from anything the provider echoes).
``details`` carries ``provider``, ``model``, ``status`` and ``attempts`` where known.
"""

from __future__ import annotations

from tapas_mcp.errors import TapasError

__all__ = [
    "LLMError",
    "LLMAuthError",
    "LLMModelNotFound",
    "LLMBadRequest",
    "LLMBadResponse",
    "LLMUnavailable",
    "LLMTimeout",
    "LLMScriptExhausted",
]


class LLMError(TapasError):
    """Base class of every LLM-layer failure."""

    code = "llm_error"


class LLMAuthError(LLMError):
    code = "llm_auth"


class LLMModelNotFound(LLMError):
    code = "llm_model_not_found"


class LLMBadRequest(LLMError):
    code = "llm_bad_request"


class LLMBadResponse(LLMError):
    """The provider answered, but not with something usable; asking again may work."""

    code = "llm_bad_response"
    retryable = True


class LLMUnavailable(LLMError):
    """The provider could not be reached or kept failing; try again later."""

    code = "llm_unavailable"
    retryable = True


class LLMTimeout(LLMUnavailable):
    code = "llm_timeout"


class LLMScriptExhausted(LLMError):
    code = "llm_script_exhausted"
