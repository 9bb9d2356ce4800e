"""MCP prompts (``prompts/list``, ``prompts/get``) and argument completion (``completion/complete``).

The prompt texts are data: ``resources/prompts/mcp/<name>.md``, each with a small front matter::

    ---
    title: Plan a task (you write the model)
    description: ...
    arguments:
      task: what the argument is
      workspace: optional - what the argument is
    ---
    body with {{task}}, {{workspace}}, ... and {{EXAMPLE_DOMAIN}} / {{EXAMPLE_INITIAL_STATE}} /
    {{EXAMPLE_GOAL}} (the generic example in resources/examples)

An argument whose description starts with ``optional -`` is not required. Derived placeholders
for optional arguments: ``{{<arg>_arg}}`` (``, <arg>="value"`` or empty) and ``{{<arg>_line}}``
(a sentence naming it, or empty). Completion offers workspace ids (most recent first) for every
``workspace`` argument of a prompt or resource template and the world names for ``world``.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_args

from mcp.server.mcpserver.prompts.base import Prompt, PromptArgument, UserMessage
from mcp_types import Completion, PromptReference, ResourceTemplateReference

from tapas_mcp.results import STAGES

__all__ = ["PromptSpec", "load_prompts", "render", "register"]
_OPTIONAL = "optional - "
_MAX_ARG_CHARS = 20_000
_MAX_COMPLETIONS = 100  # the spec's cap per completion response


@dataclass(frozen=True)
class PromptSpec:
    name: str
    title: str
    description: str
    arguments: tuple[tuple[str, str, bool], ...]  # (name, description, required)
    body: str


def _parse(name: str, text: str) -> PromptSpec:
    m = re.match(r"---\n(.*?)\n---\n", text, re.S)
    if m is None:
        raise ValueError(f"prompt {name}: no front matter")
    meta: dict[str, str] = {}
    args: list[tuple[str, str, bool]] = []
    in_args = False
    for line in m.group(1).splitlines():
        if line.startswith("  ") and in_args:
            key, _, desc = line.strip().partition(":")
            desc = desc.strip()
            required = not desc.startswith(_OPTIONAL)
            args.append((key.strip(), desc.removeprefix(_OPTIONAL), required))
            continue
        key, _, value = line.partition(":")
        in_args = key.strip() == "arguments"
        if not in_args:
            meta[key.strip()] = value.strip()
    return PromptSpec(name=name, title=meta.get("title", name), description=meta.get("description", ""),
                      arguments=tuple(args), body=text[m.end():])


@functools.lru_cache(maxsize=4)
def load_prompts(prompt_dir: Path, example_dir: Path) -> tuple[PromptSpec, ...]:
    """Every ``*.md`` prompt under ``prompt_dir``, the generic example filled in."""
    examples = {f"{{{{EXAMPLE_{stage.upper()}}}}}": (example_dir / f"{stage}.py").read_text(encoding="utf-8").strip()
                for stage in STAGES}
    specs = []
    for path in sorted(prompt_dir.glob("*.md")):
        spec = _parse(path.stem, path.read_text(encoding="utf-8"))
        body = spec.body
        for token, code in examples.items():
            body = body.replace(token, code)
        specs.append(PromptSpec(spec.name, spec.title, spec.description, spec.arguments, body))
    return tuple(specs)


def render(spec: PromptSpec, arguments: dict[str, Any]) -> str:
    """The prompt text with ``arguments`` filled in (ValueError for unknown or missing ones)."""
    known = {a for a, _, _ in spec.arguments}
    unknown = sorted(set(arguments) - known)
    if unknown:
        raise ValueError(f"prompt {spec.name} has no argument(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    values: dict[str, str] = {}
    for arg, _, required in spec.arguments:
        value = str(arguments.get(arg) or "").strip()[:_MAX_ARG_CHARS]
        if required and not value:
            raise ValueError(f"prompt {spec.name} needs the argument {arg}")
        values[arg] = value
        values[f"{arg}_arg"] = f', {arg}="{value}"' if value else ""
        values[f"{arg}_line"] = f"Continue in the existing {arg} `{value}`." if value else ""
    text = re.sub(r"\{\{(\w+)\}\}", lambda m: values.get(m.group(1), m.group(0)), spec.body)
    return re.sub(r"\n{3,}", "\n\n", text).strip() + "\n"


def register(mcp: Any, prompt_dir: Path, example_dir: Path, list_workspaces: Callable[[], list[str]]) -> None:
    """Add the prompts of ``prompt_dir`` and the completion handler to ``mcp`` (an ``MCPServer``).

    ``list_workspaces()`` returns workspace ids, most recent first (empty when the server is not running).
    """
    specs = load_prompts(prompt_dir, example_dir)
    for spec in specs:

        def make(spec: PromptSpec = spec):
            def fn(**arguments: Any) -> list[UserMessage]:
                return [UserMessage(render(spec, arguments))]

            return fn

        mcp.add_prompt(Prompt(
            name=spec.name, title=spec.title, description=spec.description, fn=make(),
            arguments=[PromptArgument(name=a, description=d, required=r) for a, d, r in spec.arguments],
        ))

    prompt_args = {spec.name: {a for a, _, _ in spec.arguments} for spec in specs}

    @mcp.completion()
    async def complete(ref: Any, argument: Any, context: Any) -> Completion | None:
        if isinstance(ref, PromptReference):
            if argument.name not in prompt_args.get(ref.name, set()):
                return None
        elif not isinstance(ref, ResourceTemplateReference) or not ref.uri.startswith("tapas://workspaces/"):
            return None
        prefix = (argument.value or "").strip()
        if argument.name == "workspace":
            values = [w for w in list_workspaces() if w.startswith(prefix)]
        elif argument.name == "world":
            from tapas_mcp.server.tools_world import WorldArg  # lazy: tools_world loads ops (~170 ms)

            values = [w for w in get_args(get_args(WorldArg)[0]) if w.startswith(prefix)]
        else:
            return None
        return Completion(values=values[:_MAX_COMPLETIONS], total=len(values),
                          has_more=len(values) > _MAX_COMPLETIONS)
