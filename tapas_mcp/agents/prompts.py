"""Prompts as data: ``resources/prompts/<name>.md``, one placeholder syntax for every agent: ``{{NAME}}``.

:func:`system_prompt` fills ``{{COMMON}}`` (``common.md``: the UP conventions and the ONE generic
example from ``resources/examples``), ``{{EXAMPLE_DOMAIN}}`` / ``{{EXAMPLE_INITIAL_STATE}}`` /
``{{EXAMPLE_GOAL}}`` (the example files), ``{{ASK_POLICY}}`` (``ask_policy.<needed|always|never>.md``)
and ``{{TAU}}`` (the critic's acceptance threshold);
:func:`render` fills any template (or one section of it) with the given values: the user messages of
every agent and the feedback and tool results the generators receive.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

from tapas_mcp import _data

__all__ = ["PROMPT_DIR", "EXAMPLE_DIR", "system_prompt", "render", "AGENT_PROMPTS"]

_RESOURCES = _data.resources()
PROMPT_DIR = _RESOURCES / "prompts"
EXAMPLE_DIR = _RESOURCES / "examples"

#: agent name -> prompt file stem
AGENT_PROMPTS = {
    "domain_generator": "domain_generator",
    "initial_state_generator": "initial_state_generator",
    "goal_generator": "goal_generator",
    "critic": "critic",
    "intent_checker": "intent_checker",
}


@functools.lru_cache(maxsize=32)
def _read(path: str) -> str:
    return Path(path).read_text(encoding="utf-8")


def _example(name: str) -> str:
    return _read(str(EXAMPLE_DIR / f"{name}.py")).strip()


def system_prompt(agent: str, *, tau: float = 0.8, ask: str = "needed") -> str:
    """The system prompt of ``agent`` with every placeholder filled in (``ask``: the ask policy)."""
    stem = AGENT_PROMPTS.get(agent, agent)
    text = _read(str(PROMPT_DIR / f"{stem}.md"))
    if "{{ASK_POLICY}}" in text:
        text = text.replace("{{ASK_POLICY}}", _read(str(PROMPT_DIR / f"ask_policy.{ask}.md")).strip())
    if "{{COMMON}}" in text:
        text = text.replace("{{COMMON}}", _read(str(PROMPT_DIR / "common.md")))
    for key, name in (("EXAMPLE_DOMAIN", "domain"), ("EXAMPLE_INITIAL_STATE", "initial_state"), ("EXAMPLE_GOAL", "goal")):
        token = "{{" + key + "}}"
        if token in text:
            text = text.replace(token, _example(name))
    return text.replace("{{TAU}}", f"{tau:g}").strip() + "\n"


def render(name: str, section: str | None = None, /, **values: object) -> str:
    """``resources/prompts/<name>.md`` (or its ``section``: the text after a line ``<!-- section -->``) with
    every ``{{KEY}}`` replaced by ``values[KEY]``; a paragraph is left out (an optional section) when its
    placeholders are all given as ``""`` or None, or one of them is given as None."""
    text = _read(str(PROMPT_DIR / f"{name}.md"))
    if section is not None:
        parts = re.split(r"^<!-- ([\w.]+) -->\n", text, flags=re.M)
        text = dict(zip(parts[1::2], parts[2::2]))[section]
    paragraphs = []
    for text in text.split("\n\n"):
        keys = re.findall(r"\{\{(\w+)\}\}", text)
        given = [values[k] for k in keys if k in values]
        if keys and (None in given or len(given) == len(keys) and all(v == "" for v in given)):
            continue
        paragraphs.append(re.sub(r"\{\{(\w+)\}\}", lambda m: str(values.get(m.group(1), m.group(0))), text))
    return "\n\n".join(paragraphs).strip()
