"""Plan abstraction (paper §IV-B): a solved plan -> numbered natural-language instructions.

The planner's steps (``move(pos-0-1, pos-0-2, h0)``) carry parameters that only the symbolic model
needs (heights, levels, counters). The executor and the user need instructions ("Move from
position pos-0-1 to position pos-0-2."). Two ways to get them:

* :func:`template_instructions` - deterministic, no LLM: the action name humanised, each argument
  with its type noun and a preposition inferred from the parameter's name, type and position, and
  internal parameters left out (listed in ``Instruction.omitted``). Always available; also the
  fallback of the LLM path.
* :func:`translate_steps` - the ``translator`` agent (prompt ``resources/prompts/translator.md``)
  rewrites the steps as fluent sentences. Its JSON reply is validated strictly (one entry per step,
  same order, non-empty, object names kept, internal parameters left out); one retry with the
  problems as feedback, then the template with a warning. A bad or unreachable LLM never fails the
  translation: the caller always gets instructions, and the warnings say what happened.

Object names are never rewritten (``pos-0-1`` stays ``pos-0-1``): the executor maps them to the
world's objects, so a "prettier" name would lose information.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.prompts import render, system_prompt
from tapas_mcp.agents.turns import CONTINUE, AgentLLM, Transcript, converse
from tapas_mcp.errors import PDDLError
from tapas_mcp.llm import LLMBackend, LLMBadResponse, LLMError, LLMResponse, Message
from tapas_mcp.planning.pddl.decls import decl_type, parse_domain
from tapas_mcp.planning.pddl.sexpr import DEFAULT_MAX_BYTES, Source, clean_text
from tapas_mcp.results import ModelSummary, PlanStep
from tapas_mcp.vocab import normalise, tokens

__all__ = [
    "AGENT",
    "ActionSignatures",
    "Instruction",
    "TranslationOutcome",
    "action_signatures",
    "is_internal",
    "parse_pddl_signatures",
    "parse_translation",
    "render_markdown",
    "template_instruction",
    "template_instructions",
    "translate_steps",
]

AGENT = "translator"

#: action name -> [(parameter name, type name)] in declaration order
ActionSignatures = dict[str, list[tuple[str, str]]]

MAX_TEXT_CHARS = 400


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Instruction(_M):
    """One plan step as a natural-language instruction."""

    index: int = Field(description="0-based position in the plan")
    action: str = Field(description="the plan's action name")
    args: list[str] = Field(default_factory=list, description="all arguments of the plan step")
    text: str = Field(description="the instruction, e.g. 'Move from position pos-0-1 to position pos-0-2.'")
    omitted: list[str] = Field(default_factory=list,
                               description="arguments left out of the text as internal (heights, levels, counters)")


class TranslationOutcome(_M):
    instructions: list[Instruction]
    source: Literal["llm", "template"] = Field(description="who wrote the texts")
    warnings: list[str] = Field(default_factory=list, description="e.g. why the LLM's texts were not used")


# ------------------------------------------------------------------------------- signatures


def parse_pddl_signatures(domain_pddl: str) -> ActionSignatures:
    """Action signatures from domain PDDL text (durative actions included), read with the planning
    layer's reader (:mod:`tapas_mcp.planning.pddl`). Lenient: a domain that does not read gives no
    signatures (the plain template), never an error (the domain was already checked when it was stored)."""
    try:
        dom = parse_domain(Source(clean_text(domain_pddl or "", "domain", DEFAULT_MAX_BYTES), "domain"))
    except PDDLError:
        return {}
    return {a.name.text: [(d.name.text.lstrip("?"), (decl_type(d) or ["object"])[0]) for d in a.params]
            for a in dom.actions if a.node.head() in (":action", ":durative-action")}


def action_signatures(summary_or_pddl: ModelSummary | Mapping[str, Any] | str | None) -> ActionSignatures:
    """Signatures from a :class:`ModelSummary` (or its JSON, or a build record's JSON with a
    ``summary``) or from domain PDDL text. ``None`` / unreadable input -> ``{}`` (plain template)."""
    if summary_or_pddl is None:
        return {}
    if isinstance(summary_or_pddl, str):
        return parse_pddl_signatures(summary_or_pddl)
    data: Any = summary_or_pddl
    if isinstance(data, Mapping):
        if "summary" in data and isinstance(data.get("summary"), Mapping):
            data = data["summary"]
        try:
            data = ModelSummary.model_validate(data)
        except ValueError:
            return {}
    if not isinstance(data, ModelSummary):
        return {}
    return {a.name: [(p.name, (p.type or "object")) for p in a.params] for a in data.actions}


def _lookup(actions: ActionSignatures | None, action: str) -> list[tuple[str, str]] | None:
    if not actions:
        return None
    if action in actions:
        return actions[action]
    key = normalise(action)
    for name, sig in actions.items():
        if normalise(name) == key:
            return sig
    return None


# ------------------------------------------------------------------------------- vocabulary

_INTERNAL_TYPE_WORDS = {
    "height", "numb", "num", "number", "level", "count", "counter", "int", "integer", "real", "time",
    "timestep", "index", "idx", "amount", "quantity", "nat", "natural", "digit", "lvl",
}
#: object names that look like counters when the type says nothing: h0, n1, l2, level-3
_INTERNAL_OBJECT = re.compile(r"^(?:[hnl]|lv|lvl|level|height|num|numb|count|cnt)[-_]?\d+$", re.IGNORECASE)
_GENERIC_TYPES = {"", "object", "obj", "thing", "entity", "item"}

_AGENT_TYPES = {"robot", "hoist", "agent", "rover", "drone", "robby", "manipulator"}
_TOOL_TYPES = {"hand", "gripper", "arm", "tool", "wrench", "jack", "pump", "effector", "hammer", "spanner"}
_COLOUR_TYPES = {"color", "colour", "paint"}
_SOURCE_TYPES = {"dispenser", "tap", "source", "supply", "stock"}
_ROOM_TYPES = {"room", "place", "depot", "city", "building", "kitchen", "warehouse"}
_LOCATION_TYPES = _ROOM_TYPES | {
    "position", "pos", "location", "loc", "tile", "cell", "square", "area", "storearea", "transitarea", "airport",
    "waypoint", "site", "spot", "field", "node", "point", "region", "zone",
}
_CONTAINER_TYPES = {
    "container", "box", "shaker", "shot", "glass", "cup", "bowl", "fridge", "microwave", "boot", "bag", "drawer",
    "cabinet", "truck", "airplane", "vehicle", "basket", "bin", "jar", "pot", "oven", "trunk",
}

_MOVE_VERBS = {"move", "go", "walk", "drive", "fly", "navigate", "travel", "sail", "climb", "run", "ride", "come"}
_DIRECTIONS = {"up", "down", "left", "right", "north", "south", "east", "west", "forward", "backward", "back"}
_TAKE_VERBS = {"pick", "unstack", "take", "grab", "grasp", "lift", "fetch", "remove", "get", "unload", "collect",
               "retrieve", "debark", "disembark", "withdraw", "extract"}
_PUT_VERBS = {"put", "place", "stack", "drop", "insert", "load", "pour", "leave", "deposit", "store", "board",
              "embark", "release", "hang", "set"}
_WITH_VERBS = {"fill", "refill", "paint", "cover", "feed", "supply", "wash", "clean", "coat"}
_ON_VERBS = {"loosen", "tighten", "undo", "do", "screw", "unscrew", "fasten", "unfasten", "attach", "detach",
             "mount", "unmount", "lock", "unlock", "press", "push", "pull", "open", "close"}
_CHANGE_VERBS = {"change", "switch", "swap", "convert", "turn", "exchange"}
_COMPOUNDS = {"pickup": "pick up", "putdown": "put down", "putaway": "put away", "goto": "go to",
              "moveto": "move to", "putin": "put in", "puton": "put on", "takeout": "take out"}
_ARTICLE_VERBS = {"place", "put", "remove", "create", "destroy", "build", "make", "add", "delete", "drop", "take",
                  "pick", "get", "fetch", "grab", "lift", "stack", "insert", "load", "unload"}
_PARTICLES = {"up", "down", "away", "out", "in", "on", "off", "over", "back", "to", "from", "into"}

_NAME_PREPS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^(?:from|src|source|origin|orig|start)\d*$|from$"), "from"),
    (re.compile(r"^(?:to|dest|destination|target|goal|end)\d*$"), "to"),
    (re.compile(r"^(?:on|onto|under\w*|below|support|base)\d*$"), "on"),
    (re.compile(r"^(?:in|into|inside)\d*$"), "into"),
    (re.compile(r"^(?:at|where)\d*$"), "at"),
    (re.compile(r"^(?:with|using|tool)\d*$"), "with"),
)


#: a parameter for where the robot stands while acting elsewhere (termes ``place-block ?rpos ?bpos``)
_STANDING = re.compile(r"^(?:r|robot|agent|self)[-_]?(?:pos|loc|position|location)\d*$")


def _words(name: str) -> list[str]:
    """The words of a name for a sentence (:func:`tapas_mcp.vocab.tokens`; compounds spelled out:
    pickup -> pick up)."""
    return [w for t in tokens(name) for w in _COMPOUNDS.get(t, t).split()]


def _type_words(typ: str) -> set[str]:
    return {w for w in re.split(r"[^a-z]+", (typ or "").lower()) if w}


def is_internal(param: str | None, typ: str | None, arg: str) -> bool:
    """True for parameters only the symbolic model needs: numeric levels, heights, counters.

    The type decides when it is informative (``numb``, ``height``, ``level``, UP ``int[0,5]`` ...);
    for untyped parameters (or no signature) an object name like ``h0`` / ``n1`` / ``l2`` does.
    """
    t = (typ or "").strip().lower()
    if t.startswith(("int", "real")) or t in ("bool", "boolean"):
        return True
    if _type_words(t) & _INTERNAL_TYPE_WORDS:
        return True
    if t in _GENERIC_TYPES:
        return bool(_INTERNAL_OBJECT.match(arg.strip()))
    return False


def _name_prep(param: str) -> str | None:
    p = param.lower().lstrip("?")
    for rx, prep in _NAME_PREPS:
        if rx.match(p):
            return prep
    return None


def _noun_phrase(typ: str, arg: str, name_words: Sequence[str] = ()) -> str:
    """``position`` + ``pos-0-1`` -> ``position pos-0-1``; no noun when the type is generic, the
    object's name already says it (``shot`` + ``shot1`` -> ``shot1``) or the action's name does
    (``change-color`` ... ``black``)."""
    t = (typ or "").strip().lower()
    if t in _GENERIC_TYPES or (_words(t) and " ".join(_words(t)) in name_words):
        return arg
    compact_t = normalise(t)
    if compact_t and compact_t in normalise(arg):
        return arg
    return f"{' '.join(_words(typ))} {arg}"


def _join(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _sentence(text: str) -> str:
    text = re.sub(r"\s+", " ", text).strip()
    if not text:
        return text
    text = text[0].upper() + text[1:]
    return text if text.endswith((".", "!", "?")) else text + "."


def _plain(step: PlanStep) -> Instruction:
    kept = [a for a in step.args if not is_internal(None, None, a)]
    omitted = [a for a in step.args if is_internal(None, None, a)]
    verb = " ".join(_words(step.action)) or step.action
    text = verb + (" " + ", ".join(kept) if kept else "")
    return Instruction(index=step.index, action=step.action, args=list(step.args), text=_sentence(text),
                       omitted=omitted)


def template_instruction(step: PlanStep, signature: Sequence[tuple[str, str]] | None) -> Instruction:
    """One step as a sentence (see the module docstring); without a matching signature, the plain
    form ``Action a, b.`` (internal-looking names still omitted).

    Roles, in order of precedence: the first agent-typed argument (robot, hoist ...) is the subject
    (``Robot robot1: ...``); parameter names (``from``, ``to``, ``underob`` ...); the verb's class
    (moving: locations from -> to; changing: two of a type from -> to); types (tools and colours
    ``with``, dispensers ``from``); the first remaining argument is the direct object; the rest by
    verb class and type (containers ``into``/``in``, rooms ``in``, places ``at``/``on``); whatever
    is still unexplained goes in parentheses rather than behind a guessed preposition.
    """
    if signature is None or len(signature) != len(step.args):
        return _plain(step)
    verb_words = _words(step.action) or [step.action]
    head = verb_words[0]
    if head in _DIRECTIONS:
        verb_words = ["move", *verb_words]
        head = "move"
    name_words = verb_words[1:]
    is_move = head in _MOVE_VERBS
    is_take = head in _TAKE_VERBS
    is_put = head in _PUT_VERBS
    compound = len(verb_words) > 1 and verb_words[1] not in _PARTICLES  # place-block: the name has its object

    params = [(str(n), str(t or "object").lower(), a) for (n, t), a in zip(signature, step.args)]
    omitted = [a for n, t, a in params if is_internal(n, t, a)]
    kept = [(i, n.lower().lstrip("?"), t, a) for i, (n, t, a) in enumerate(params) if not is_internal(n, t, a)]

    role: dict[int, str] = {}  # position -> "subject", "" (direct object), a preposition, or "()"
    last: set[int] = set()  # phrases that go after the others (where the robot stands)
    subject: tuple[str, str] | None = None
    agents = [k for k in kept if _type_words(k[2]) & _AGENT_TYPES]
    if agents:
        i, _, t, a = agents[0]
        subject = (t, a)
        role[i] = "subject"

    # 1. parameter names (from/to/on/...), adjusted by the verb (unstack ... ?underob -> from)
    for i, n, _t, _a in kept:
        if i in role:
            continue
        prep = _name_prep(n)
        if prep == "on" and is_take:
            prep = "from"
        if prep:
            role[i] = prep
    # 2. moving: two locations from -> to; changing: two of one type from -> to
    rest = [k for k in kept if k[0] not in role]
    if is_move:
        locs = [k for k in rest if _type_words(k[2]) & _LOCATION_TYPES]
        taken = set(role.values())
        if len(locs) >= 2 and not {"from", "to"} & taken:
            role[locs[0][0]], role[locs[1][0]] = "from", "to"
        elif len(locs) == 1:
            role[locs[0][0]] = "from" if "to" in taken else "to"
    if head in _CHANGE_VERBS:
        by_type: dict[str, list[int]] = {}
        for i, _n, t, _a in rest:
            by_type.setdefault(t, []).append(i)
        for idxs in by_type.values():
            if len(idxs) == 2 and not any(i in role for i in idxs):
                role[idxs[0]], role[idxs[1]] = "from", "to"
    # 3. types: tools and colours "with", sources "from"; where the robot stands
    for i, n, t, _a in kept:
        if i in role:
            continue
        words = _type_words(t)
        if words & (_TOOL_TYPES | _COLOUR_TYPES):
            role[i] = "with"
        elif words & _SOURCE_TYPES:
            role[i] = "from"
        elif _STANDING.match(n) and words & _LOCATION_TYPES:
            role[i] = "from"
            last.add(i)
    # 4. the direct object, then the rest by verb class and type
    direct: int | None = None
    direct_type: str | None = None
    for i, _n, t, _a in kept:
        if i in role:
            continue
        words = _type_words(t)
        is_loc = bool(words & _LOCATION_TYPES)
        if direct is None and not (is_loc and (is_move or compound)):
            direct, direct_type = i, t
            role[i] = ""
            continue
        used_preps = set(role.values())
        if words & _CONTAINER_TYPES:
            role[i] = "from" if is_take else "into" if is_put else "in"
        elif is_loc:
            if words & _ROOM_TYPES:
                role[i] = "in"
            elif (is_take and "from" not in used_preps) or (t == direct_type and not is_put):
                role[i] = "from"
            elif is_put and not compound and not {"on", "into"} & used_preps:
                role[i] = "on"
            else:
                role[i] = "at"
        elif is_take and "from" not in used_preps:
            role[i] = "from"
        elif is_put and not {"on", "into", "onto"} & used_preps and (
                t in _GENERIC_TYPES or {"on", "in"} & set(verb_words)):
            role[i] = "into" if "in" in verb_words else "on"  # put-on-wheel(r1, hub) -> onto the hub
        elif head in _WITH_VERBS and "with" not in used_preps:
            role[i] = "with"
        elif head in _ON_VERBS and direct is not None and "on" not in used_preps:
            role[i] = "on"
        else:
            role[i] = "()"

    # an argument whose type noun is a word of the action's name goes right there
    # (pour-shot-to-clean-shaker(shot4, ..., shaker1) -> "Pour shot4 to clean shaker1")
    verb_out = list(verb_words)
    placed: dict[int, int] = {}  # param position -> word position in the name
    for i, _n, t, a in kept:
        if role.get(i) in ("subject", "from", "to", "with"):
            continue
        tw = " ".join(_words(t))
        if tw and tw in verb_out[1:]:
            pos = verb_out.index(tw, 1)
            verb_out[pos] = _noun_phrase(t, a)
            placed[i] = pos
    if direct is not None and direct not in placed and 1 in placed.values():
        role[direct] = "()"  # the name's own object took the direct object's place
        direct = None

    # the name's own object that no argument stands for gets an article: place-block -> "Place a block"
    param_nouns = {" ".join(_words(t)) for _i, _n, t, _a in kept}
    if (compound and head in _ARTICLE_VERBS and verb_out[1] == verb_words[1] and len(verb_words) == 2
            and verb_words[1] not in param_nouns and not verb_words[1].endswith("ing")):
        verb_out.insert(1, "an" if verb_words[1][0] in "aeiou" else "a")
    parts = [" ".join(verb_out)]
    if direct is not None and direct not in placed:
        parts.append(_noun_phrase(params[direct][1], params[direct][2], name_words))
    groups: list[tuple[str, list[str]]] = []
    extras: list[str] = []
    order = [k for k in kept if k[0] not in last] + [k for k in kept if k[0] in last]
    for i, _n, t, a in order:
        r = role.get(i)
        if i in placed or r in (None, "", "subject"):
            continue
        np = _noun_phrase(t, a, name_words)
        if r == "()":
            extras.append(np)
            continue
        if r == "on" and "on" in verb_words:
            r = "onto"
        if groups and groups[-1][0] == r:
            groups[-1][1].append(np)
        else:
            groups.append((r, [np]))
    if groups and len(verb_out) > 1 and verb_out[-1] in _PARTICLES and groups[0][0] in (
            verb_out[-1], {"in": "into", "on": "onto"}.get(verb_out[-1])):
        parts[0] = " ".join(verb_out[:-1])  # put_in(salmon, microwave) -> "Put salmon into ...", walk_to -> "Walk to"
    parts += [f"{prep} {_join(nps)}" for prep, nps in groups]
    if extras:
        parts.append("(" + ", ".join(extras) + ")")
    body = " ".join(parts)
    if subject is not None:
        t, a = subject
        body = f"{' '.join(_words(t)).capitalize()} {a}: {body}"
    return Instruction(index=step.index, action=step.action, args=list(step.args), text=_sentence(body),
                       omitted=omitted)


def template_instructions(steps: Sequence[PlanStep], actions: ActionSignatures | None = None) -> list[Instruction]:
    """One deterministic instruction per step, in plan order."""
    return [template_instruction(s, _lookup(actions, s.action)) for s in steps]


def render_markdown(instructions: Sequence[Instruction]) -> str:
    """``1. Move from ...`` - one numbered line per instruction."""
    return "".join(f"{n}. {ins.text}\n" for n, ins in enumerate(instructions, 1))


# ------------------------------------------------------------------------------- the LLM path

_LIST_MARK = re.compile(r"^(?:\d+[.)]|[-*\u2022])\s+")
_FENCED = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL)


def _mentions(text: str, name: str) -> bool:
    return re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text, flags=re.IGNORECASE) is not None


def parse_translation(reply: str, steps: Sequence[PlanStep], drafts: Sequence[Instruction]) -> tuple[list[str], list[str]]:
    """(texts, problems) from the translator's reply. Strict: exactly one entry per step, indices
    0..n-1 in order, non-empty texts of at most MAX_TEXT_CHARS, every step's object names kept,
    no internal parameter mentioned. ``problems`` empty means the texts are usable."""
    raw = (reply or "").strip()
    fenced = _FENCED.search(raw)
    if fenced:
        raw = fenced.group(1).strip()
    data: Any
    try:
        data = json.loads(raw)
    except ValueError:
        m = re.search(r"[\[{].*[\]}]", raw, re.DOTALL)
        try:
            data = json.loads(m.group(0)) if m else None
        except ValueError:
            data = None
    if isinstance(data, Mapping):
        data = data.get("instructions", data.get("steps"))
    if not isinstance(data, list):
        return [], ['the reply is not JSON of the form {"instructions": [{"index": 0, "text": "..."}, ...]}']
    problems: list[str] = []
    if len(data) != len(steps):
        problems.append(f"the reply has {len(data)} instructions; the plan has {len(steps)} steps "
                        "(exactly one instruction per step, no steps added, merged or dropped)")
    texts: list[str] = []
    for pos, item in enumerate(data[:len(steps)]):
        if not isinstance(item, Mapping):
            problems.append(f"entry {pos} is not an object with index and text")
            texts.append("")
            continue
        idx, text = item.get("index"), item.get("text")
        if not isinstance(idx, int) or isinstance(idx, bool) or idx != steps[pos].index:
            problems.append(f"entry {pos} has index {idx!r}; expected {steps[pos].index} (same order as the plan)")
        if not isinstance(text, str) or not text.strip():
            problems.append(f"entry {pos} (step {steps[pos].index}) has no text")
            texts.append("")
            continue
        text = _LIST_MARK.sub("", " ".join(text.split()))  # "3. Move ..." -> "Move ..." (we number them)
        if not text:
            problems.append(f"entry {pos} (step {steps[pos].index}) has no text")
            texts.append("")
            continue
        if len(text) > MAX_TEXT_CHARS:
            problems.append(f"step {steps[pos].index}: the text is longer than {MAX_TEXT_CHARS} characters")
        draft = drafts[pos]
        kept = [a for a in draft.args if a not in draft.omitted]
        missing = [a for a in dict.fromkeys(kept) if not _mentions(text, a)]
        if missing:
            problems.append(f"step {steps[pos].index} ({steps[pos].text()}): keep the object name(s) "
                            f"{', '.join(missing)} exactly as written")
        leaked = [a for a in dict.fromkeys(draft.omitted) if a not in kept and _mentions(text, a)]
        if leaked:
            problems.append(f"step {steps[pos].index}: leave out the internal parameter(s) {', '.join(leaked)}")
        texts.append(text)
    return texts, problems


def _user_message(steps: Sequence[PlanStep], drafts: Sequence[Instruction], actions: ActionSignatures | None,
                  task: str | None) -> str:
    sigs = [f"- {name}(" + ", ".join(f"{p}: {t}" for p, t in sig) + ")"
            for name in sorted({s.action for s in steps}) if (sig := _lookup(actions, name)) is not None]
    return render("translator.user", TASK=(task or "").strip()[:4000], COUNT=len(steps), SIGNATURES="\n".join(sigs),
                  STEPS="\n".join(f"{s.index}. {s.text()}" + (f"  omit: {', '.join(d.omitted)}" if d.omitted else "")
                                  + f"  draft: {d.text}" for s, d in zip(steps, drafts)),
                  FIRST=steps[0].index if steps else 0)


async def translate_steps(steps: Sequence[PlanStep], *, actions: ActionSignatures | None = None,
                          backend: LLMBackend | None = None, task: str | None = None,
                          max_tokens: int | None = None, workspace: str | None = None) -> TranslationOutcome:
    """Instructions for ``steps``: the LLM's texts when ``backend`` is given and its reply passes
    :func:`parse_translation` (one retry with the problems as feedback), else the template.

    Never raises for a bad LLM: a malformed reply (after the retry) or an LLM error (unreachable,
    auth, ...) gives the template and a warning that says which.
    """
    steps = list(steps)
    drafts = template_instructions(steps, actions)
    if backend is None or not steps:
        return TranslationOutcome(instructions=drafts, source="template")
    transcript = Transcript(messages=[Message.user(_user_message(steps, drafts, actions, task))])
    rejected: list[str] = []  # the first reply's problems, reported when the retry is used

    def template(why: str) -> TranslationOutcome:
        return TranslationOutcome(instructions=drafts, source="template",
                                  warnings=[f"{why}; the instructions come from the deterministic template"])

    def again(reply_text: str, problems: list[str]) -> Any:
        """One retry with the problems as feedback; after a second rejection, the template."""
        if rejected:
            return template("the translator's reply was rejected twice (" + "; ".join(_first(problems)) + ")")
        rejected.extend(problems)
        transcript.messages += [Message.assistant(reply_text[:8000] or "(unreadable)"), Message.user(
            render("translator.retry", PROBLEMS="\n".join(f"- {p}" for p in _first(problems))))]
        return CONTINUE

    async def judge(resp: LLMResponse) -> Any:
        texts, problems = parse_translation(resp.text, steps, drafts)
        if problems:
            transcript.messages.pop()  # the reply goes back in (cut to size) with the feedback
            return again(resp.text, problems)
        warnings = ([(f"the translator's first reply was rejected ({'; '.join(_first(rejected))}); "
                      "its corrected reply was used")] if rejected else [])
        return TranslationOutcome(instructions=[d.model_copy(update={"text": t}) for d, t in zip(drafts, texts)],
                                  source="llm", warnings=warnings)

    llm = AgentLLM(backend, AGENT, workspace, max_tokens)
    while True:
        try:
            return await converse(llm, Message.system(system_prompt(AGENT)), transcript, None, on_reply=judge,
                                  json_reply=True)
        except LLMBadResponse as exc:  # the provider answered with something unreadable: retry
            if (out := again("", [f"the reply could not be read ({exc.message})"])) is not CONTINUE:
                return out
        except LLMError as exc:  # unreachable, auth, model not found ...: no point in retrying
            return template(f"the translator LLM could not be used ({exc.code}: {exc.message})")


def _first(problems: Sequence[str], n: int = 5) -> list[str]:
    out = list(problems[:n])
    if len(problems) > n:
        out.append(f"... and {len(problems) - n} more")
    return out
