"""Compact, portable tool schemas for ``tools/list`` (private to the server package).

pydantic's JSON schemas carry much that no client uses: an auto-generated ``title`` on every node,
``default`` and ``additionalProperties: false`` on every output field, and every nested model's
field descriptions in every tool that returns it (the 21 tools repeat the same models; MCP has no
way to share a definition between tools). :func:`compact_server` rewrites the published schemas
once, after every tool is registered:

* input schemas keep every description and every non-null default; an optional argument is
  published without its ``null`` branch (omit it instead; the server still accepts null), which
  is also what single-type schema dialects (e.g. Gemini function declarations) can express;
* tool annotations leave out the hints that equal the spec's defaults (readOnlyHint false,
  destructiveHint true, idempotentHint false, openWorldHint true);
* ``anyOf`` of integer and number keeps number (it covers integers);
* tool descriptions (docstrings) lose their indentation and line breaks inside paragraphs;
* output schemas drop value constraints (lengths, patterns, bounds); they keep the result's own
  field descriptions and required fields and the full structure (properties and their types) of
  every model; nested models lose their per-field descriptions and ``required`` lists (a result
  carries every field of its models anyway), and the bookkeeping and flat record models in
  :data:`OPAQUE_MODELS` (LLM usage, per-generation logs, sandbox layers, metrics, the parts of a
  model summary, side effects, goal-atom checks) are published as plain objects with a short
  description (the fields, for the flat records).

Only what is published changes: results are still built and validated from the pydantic models,
and every result validates against the compact schema (tests/server/test_result_schemas.py).
"""

from __future__ import annotations

import inspect
from typing import Any

__all__ = ["OPAQUE_MODELS", "compact_annotations", "compact_input", "compact_output", "compact_server"]

#: model name -> what it is; published as a plain object described by this and its field names
OPAQUE_MODELS = {
    "UsageSnapshot": "LLM calls and tokens",
    "StageOutcome": "one agent generation",
    "AdaptationRecord": "one change request",
    "IntentCheck": "{verdict, violated, rounds, revisions, history, note}",
    "SandboxReport": "sandbox layers",
    "DebugResult": "as the debug tool returns it",
    "ReplanRecord": "one re-planning",
    "ObjectState": "one world object",
    "ExecutionMetrics": "steps and times",
    "SkillMetrics": "steps and times",
    "WorldChange": "{kind, fact, change, object, text}: a change the goal did not ask for",
    "AtomCheck": "{goal, world_atom, negative, holds, judged_by, mapping}: one goal atom checked",
    # the parts of a ModelSummary: flat records of names, type names and expressions
    "TypeInfo": "{name, parent}",
    "FluentInfo": "{name, type, params: [{name, type}], default}",
    "ActionInfo": "{name, params: [{name, type}], preconditions, effects}",
    "ObjectInfo": "{name, type}",
}

_SCHEMA_MAPS = ("properties", "$defs", "patternProperties")


def _strip(node: Any, drop: frozenset[str]) -> Any:
    """``node`` without the keywords in ``drop`` (property names are never touched)."""
    if isinstance(node, list):
        return [_strip(x, drop) for x in node]
    if not isinstance(node, dict):
        return node
    out: dict[str, Any] = {}
    for key, value in node.items():
        if key in _SCHEMA_MAPS and isinstance(value, dict):
            out[key] = {name: _strip(sub, drop) for name, sub in value.items()}
        elif key not in drop:
            out[key] = _strip(value, drop)
    return out


def _refs(node: Any, found: set[str]) -> set[str]:
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            found.add(ref.removeprefix("#/$defs/"))
        for value in node.values():
            _refs(value, found)
    elif isinstance(node, list):
        for value in node:
            _refs(value, found)
    return found


def _without_null(schema: dict[str, Any]) -> dict[str, Any]:
    branches = schema.get("anyOf")
    if not isinstance(branches, list) or {"type": "null"} not in branches:
        return schema
    rest = [b for b in branches if b != {"type": "null"}]
    out = {k: v for k, v in schema.items() if k != "anyOf" and not (k == "default" and v is None)}
    if len(rest) == 1:
        return {**rest[0], **out}
    return {"anyOf": rest, **out}


def _bottom_up(node: Any, rewrite: Any) -> Any:
    """``rewrite(d)`` applied to every dict of ``node``, innermost first."""
    if isinstance(node, list):
        return [_bottom_up(x, rewrite) for x in node]
    if not isinstance(node, dict):
        return node
    return rewrite({k: _bottom_up(v, rewrite) for k, v in node.items()})


def _number_covers_integer(node: dict[str, Any]) -> dict[str, Any]:
    """``anyOf`` with both ``{"type": "integer"}`` and ``{"type": "number"}``: the integer branch adds nothing."""
    branches = node.get("anyOf")
    if isinstance(branches, list) and {"type": "number"} in branches and {"type": "integer"} in branches:
        node["anyOf"] = [b for b in branches if b != {"type": "integer"}]
    return node


def _merge_enums(node: dict[str, Any]) -> dict[str, Any]:
    """``anyOf`` of string enums/consts -> one enum (pydantic writes ``Literal[...] | Literal[...]`` so)."""
    branches = node.get("anyOf")
    if (isinstance(branches, list) and branches
            and all(isinstance(b, dict) and set(b) <= {"enum", "const", "type"} and b.get("type") == "string"
                    and ("enum" in b or "const" in b) for b in branches)):
        values = [v for b in branches for v in (b["enum"] if "enum" in b else [b["const"]])]
        node = {**{k: v for k, v in node.items() if k != "anyOf"}, "enum": values, "type": "string"}
    return node


def _simplify(node: Any) -> Any:
    return _bottom_up(node, lambda d: _number_covers_integer(_merge_enums(d)))


#: the spec's defaults of the tool annotation hints: a hint equal to its default says nothing
_HINT_DEFAULTS = {"read_only_hint": False, "destructive_hint": True, "idempotent_hint": False, "open_world_hint": True}


def compact_annotations(annotations: Any) -> Any:
    """``annotations`` without the hints that equal the spec's defaults (same meaning, fewer bytes)."""
    if annotations is None:
        return None
    return annotations.model_copy(update={k: None for k, default in _HINT_DEFAULTS.items()
                                          if getattr(annotations, k, None) is default})


def compact_input(schema: dict[str, Any]) -> dict[str, Any]:
    schema = _simplify(_strip(schema, frozenset({"title"})))
    required = set(schema.get("required", []))
    props = schema.get("properties") or {}
    schema["properties"] = {name: (sub if name in required else _without_null(sub)) for name, sub in props.items()}
    return schema


def compact_output(schema: dict[str, Any]) -> dict[str, Any]:
    # an output's value constraints (lengths, patterns, bounds) tell a client nothing it can act on
    noise = frozenset({"title", "default", "additionalProperties", "pattern", "maxLength", "minLength",
                       "maxItems", "minItems", "minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"})
    defs = schema.get("$defs") or {}
    # the root's own description is the model's docstring: the tool's description says what it returns
    own = {k: v for k, v in schema.items() if k not in ("$defs", "description")}
    root = _simplify(_strip(own, noise))
    kept: dict[str, Any] = {}
    for name, sub in defs.items():
        if name in OPAQUE_MODELS:
            kept[name] = {"type": "object", "description": OPAQUE_MODELS[name]}
        else:
            kept[name] = _simplify(_strip(sub, noise | {"description", "required"}))
    reachable: set[str] = set()
    todo = _refs(root, set())
    while todo:
        name = todo.pop()
        if name in reachable or name not in kept:
            continue
        reachable.add(name)
        todo |= _refs(kept[name], set())
    if reachable:
        root["$defs"] = {name: kept[name] for name in kept if name in reachable}
    return root


def compact_server(mcp: Any) -> None:
    """Rewrite the published schemas of every tool registered on ``mcp`` (an ``MCPServer``)."""
    for tool in mcp._tool_manager.list_tools():
        if tool.description:  # a docstring: without its indentation, paragraphs unwrapped
            paragraphs = inspect.cleandoc(tool.description).split("\n\n")
            tool.description = "\n\n".join(" ".join(p.split()) for p in paragraphs)
        tool.parameters = compact_input(tool.parameters)
        tool.annotations = compact_annotations(tool.annotations)
        if tool.fn_metadata.output_schema is not None:
            tool.fn_metadata.output_schema = compact_output(tool.fn_metadata.output_schema)
