"""Compact, portable tool schemas for ``tools/list`` (private to the server package).

pydantic's JSON schemas carry much that no client uses: an auto-generated ``title`` on every node,
``default`` and ``additionalProperties: false`` on every output field, and every nested model's
fields in every tool that returns it (the tools repeat the same models, and MCP has no way to share
a definition between tools: a ``$ref`` resolves only inside its own schema, and strict clients
compile each ``outputSchema`` on its own). :func:`compact_server` rewrites the published schemas
once, after every tool is registered (tests/server/test_result_schemas.py: at most 40 KB in all):

* input schemas keep every description and every non-null default; an optional argument is
  published without its ``null`` branch (omit it instead; the server still accepts null), which
  is also what single-type schema dialects (e.g. Gemini function declarations) can express; a
  parameter declared with :func:`cap` gets the configured size cap (``Settings``) as its
  ``maxLength`` (the server enforces the cap, in bytes, with a clear error);
* tool annotations leave out the hints that equal the spec's defaults (readOnlyHint false,
  destructiveHint true, idempotentHint false, openWorldHint true);
* ``anyOf`` of integer and number keeps number (it covers integers);
* tool descriptions (docstrings) lose their indentation and line breaks inside paragraphs;
* output schemas keep the result's own fields (types, enums, descriptions, required) and drop
  value constraints (lengths, patterns, bounds); a nested model is published in place as an
  object described by its field names (``{name, type, ...}``, or the short text in
  :data:`OPAQUE_MODELS`), so no ``$defs`` remain; nullable fields stay ``anyOf`` with a null
  branch (a ``type`` list is shorter, but the Inspector flags it as unportable);
* a tool whose result model equals an earlier tool's (generate_initial_state and generate_goal
  return generate_domain's, for example) publishes an object schema with that result's required
  fields and a description naming the earlier tool, whose schema has the fields.

Only what is published changes: results are still built and validated from the pydantic models,
and every result validates against the compact schema (tests/server/test_result_schemas.py).
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Mapping
from typing import Any

__all__ = ["CAP_KEY", "OPAQUE_MODELS", "cap", "compact_annotations", "compact_input", "compact_output",
           "compact_server"]

#: the schema keyword :func:`cap` marks a parameter with (replaced by ``maxLength`` when published)
CAP_KEY = "x-tapas-cap"

#: model name -> what it is, published instead of its field names (bookkeeping records)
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
    "DomainUpdate": "what the shared domain did",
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


def cap(setting: str) -> dict[str, str]:
    """``Field(json_schema_extra=cap("max_code_bytes"))``: publish the parameter with the configured
    size cap ``Settings.<setting>`` as its ``maxLength`` (one source: the setting; the ops layer
    enforces it in bytes with a clear error, so the argument model declares no length of its own)."""
    return {CAP_KEY: setting}


def _apply_caps(node: Any, caps: Mapping[str, int]) -> Any:
    def rewrite(d: dict[str, Any]) -> dict[str, Any]:
        setting = d.pop(CAP_KEY, None)
        if setting is not None:
            if setting not in caps:
                raise KeyError(f"no configured cap {setting!r} (known: {', '.join(sorted(caps))})")
            d["maxLength"] = caps[setting]
        return d

    return _bottom_up(node, rewrite)


def compact_input(schema: dict[str, Any], caps: Mapping[str, int] | None = None) -> dict[str, Any]:
    schema = _apply_caps(_simplify(_strip(schema, frozenset({"title"}))), caps or {})
    required = set(schema.get("required", []))
    props = schema.get("properties") or {}
    schema["properties"] = {name: (sub if name in required else _without_null(sub)) for name, sub in props.items()}
    return schema


def _joined(own: str | None, model: str) -> str:
    """A field's own description with the (field-list) description of the model it holds."""
    if not own:
        return model
    return f"{own} {model}" if model.startswith("{") else own


def _model_text(name: str, schema: dict[str, Any]) -> str:
    return OPAQUE_MODELS.get(name) or "{" + ", ".join(schema.get("properties") or {}) + "}"


def compact_output(schema: dict[str, Any]) -> dict[str, Any]:
    # an output's value constraints (lengths, patterns, bounds) tell a client nothing it can act on
    noise = frozenset({"title", "default", "additionalProperties", "pattern", "maxLength", "minLength",
                       "maxItems", "minItems", "minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"})
    defs = schema.get("$defs") or {}
    # the root's own description is the model's docstring: the tool's description says what it returns
    own = {k: v for k, v in schema.items() if k not in ("$defs", "description")}

    def inline(node: Any, depth: int = 0) -> Any:
        """Every ``$ref`` replaced in place: a model by an object described by its fields, any other
        definition (an enum) by its schema."""
        if isinstance(node, list):
            return [inline(x, depth) for x in node]
        if not isinstance(node, dict):
            return node
        out = {k: inline(v, depth) for k, v in node.items() if k != "$ref"}
        ref = node.get("$ref")
        name = ref.removeprefix("#/$defs/") if isinstance(ref, str) else None
        if name in defs and depth < 8:
            target = defs[name]
            if "properties" in target or name in OPAQUE_MODELS:
                text = _model_text(name, target)
                return {"type": "object", **out, "description": _joined(out.get("description"), text)}
            return {**inline(_strip(target, noise | {"description"}), depth + 1), **out}
        if name is not None:  # unresolvable or nested too deep: never published dangling
            return {"type": "object", **out}
        return out

    return inline(_simplify(_strip(own, noise)))


def _shared(schema: dict[str, Any], first: str) -> dict[str, Any]:
    """The schema published for a result that ``first`` (an earlier tool in the listing) returns too:
    an object with that result's required fields, pointing to ``first``'s schema for the rest."""
    out: dict[str, Any] = {"type": "object", "description": f"the same result as {first}"}
    if schema.get("required"):
        out["required"] = list(schema["required"])
    return out


def compact_server(mcp: Any, caps: Mapping[str, int] | None = None) -> None:
    """Rewrite the published schemas of every tool registered on ``mcp`` (an ``MCPServer``);
    ``caps`` (default: ``mcp.size_caps``) maps the settings named by :func:`cap` to their values."""
    caps = getattr(mcp, "size_caps", None) if caps is None else caps
    first_with: dict[str, str] = {}  # a compact output schema -> the first tool (in listing order) publishing it
    for tool in mcp._tool_manager.list_tools():
        if tool.description:  # a docstring: without its indentation, paragraphs unwrapped
            paragraphs = inspect.cleandoc(tool.description).split("\n\n")
            tool.description = "\n\n".join(" ".join(p.split()) for p in paragraphs)
        tool.parameters = compact_input(tool.parameters, caps)
        tool.annotations = compact_annotations(tool.annotations)
        if tool.fn_metadata.output_schema is not None:
            schema = compact_output(tool.fn_metadata.output_schema)
            key = json.dumps(schema, sort_keys=True)
            if key in first_with:
                schema = _shared(schema, first_with[key])
            else:
                first_with[key] = tool.name
            tool.fn_metadata.output_schema = schema
