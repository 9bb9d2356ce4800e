"""Closed-loop glue between a workspace's symbolic model and a skill world's observed facts.

* :func:`world_atom` is the one normalisation of atoms shared by goal atoms and world facts (case,
  ``_`` vs ``-``, spacing, the worlds' own spelling of predicates such as ``ontable`` ->
  ``on-table``, ``hand_empty`` -> ``handempty``), so "is the goal true in the world?" is a set test.
* :func:`model_goal_atoms` reads the goal of a workspace's current model (UP code workspaces via
  their PDDL export, PDDL workspaces from the problem text).
* :func:`replan_from_facts` re-plans from what the world reports (facts mapped onto the model's own
  predicates through ``planning.mapping.predicates``: ``(on pie table)`` is ``(on_surface pie kitchen_table)``):
  when the world's reset facts are given, a predicate no name maps may correspond by extension
  (``item_at(x, p)`` is ``inside`` for containers and ``on`` for surfaces, because the model's initial
  ``item_at`` atoms are the world's ``inside``/``on`` facts after the reset), and the facts are
  read back into it; the problem's ``:init`` is rebuilt from the observed facts (for every
  predicate the world observes, closed world), the atoms of predicates the world cannot see
  (colours, sizes, ``smaller``, numeric fluents) are kept, and the result is solved on the same
  sandboxed planner path as ``solve``.

Why text-level PDDL and not UP: the server process never imports UP for a model (untrusted code
runs in the sandbox); the exported PDDL is already in the store, and PDDL text is parsed here with
the planning layer's hygiene-checked s-expression reader, then solved in a planner worker.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.execution import WorldView
from tapas_mcp.agents.validator import ModelPredicate, extension_of
from tapas_mcp.errors import InvalidInput, PDDLError, TapasError
from tapas_mcp.ops.planning_ops import model_pddl
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.planning import api
from tapas_mcp.planning.mapping.predicates import Extension, canonical_predicate, match_predicate
from tapas_mcp.planning.pddl.decls import FORMULA_KEYWORDS, conjuncts, decl_type, parse_domain, parse_problem, subtype
from tapas_mcp.planning.pddl.sexpr import NUMBER_RE, Atom, Node, SList, Source, clean_text, flat_atom, read_sexprs
from tapas_mcp.results import PlanStep
from tapas_mcp.vocab import normalise, tokens
from tapas_mcp.world.vocabulary import WORLD_FACT_PREDICATES

__all__ = [
    "REPLAN_MESSAGE",
    "GoalAtoms",
    "ReplanResult",
    "WORLD_FACT_PREDICATES",
    "world_atom",
    "canonical_predicate",
    "model_goal_atoms",
    "replan_from_facts",
]

# The predicates each world computes from geometry (closed world), their spellings and synonyms:
# world.vocabulary (pure data, shared with the goal check).
#: other names the worlds accept for their objects (mirrors ``KitchenWorld.aliases``; pybullet-free)
_OBJECT_ALIASES = {"kitchentable": "table", "kitchen-table": "table", "kitchencounter": "counter",
                   "kitchen-counter": "counter", "oven": "microwave", "refrigerator": "fridge"}

#: how the message of a plan recorded by :func:`replan_from_facts` starts
REPLAN_MESSAGE = "re-planned from"

MAX_FACTS = 5000
MAX_FACT_CHARS = 500
#: how deep one fact or goal atom may nest (the planning reader's depth limit, for one atom)
_MAX_ATOM_DEPTH = 12


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class GoalAtoms(_Out):
    """The goal of a workspace's model as world-comparable atoms."""

    workspace: str
    source: Literal["code", "pddl"] = Field(description="model the goal was read from")
    atoms: list[str] = Field(default_factory=list, description="positive goal atoms (world_atom spelling)")
    negative: list[str] = Field(default_factory=list, description="atoms the goal requires to be false")
    unmapped: list[str] = Field(
        default_factory=list, description="goal parts that are not plain atoms (numeric, quantified, or, ...) as text")
    predicates: dict[str, ModelPredicate] = Field(
        default_factory=dict, description="the goal's predicates by normalised name: their own name and parameter types")
    spelling: dict[str, str] = Field(
        default_factory=dict, description="each atom (world_atom spelling) as the model writes it")


class ReplanResult(_Out):
    """Outcome of re-planning from observed world facts."""

    workspace: str
    status: Literal["solved", "unsolvable", "timeout", "error", "unmappable"]
    steps: list[PlanStep] = Field(default_factory=list, description="the new plan (model names)")
    plan_id: int | None = Field(default=None, description="id of the recorded plan (solved only)")
    init_atoms: list[str] = Field(default_factory=list, description="the new initial state (PDDL atoms)")
    kept_static: list[str] = Field(
        default_factory=list, description="initial atoms kept from the model: the world does not observe them")
    dropped_facts: list[str] = Field(
        default_factory=list, description="observed facts with no matching predicate / objects in the model")
    observed_predicates: list[str] = Field(default_factory=list,
                                           description="model predicates whose atoms were replaced by the facts")
    notes: list[str] = Field(default_factory=list, description="why each dropped fact was dropped, and other remarks")
    reason: str | None = Field(default=None, description="why the status is not 'solved'")
    planner: str | None = None
    elapsed_s: float = 0.0


# ------------------------------------------------------------------------------ normalisation
def _read_atom(text: str) -> SList:
    """One parenthesised atom, read by the planning layer's reader (raises InvalidInput when malformed)."""
    try:
        _, forms = read_sexprs(text, label="atom", max_bytes=4 * MAX_FACT_CHARS, max_depth=_MAX_ATOM_DEPTH,
                               outside="an atom's parentheses")
    except PDDLError as exc:
        raise InvalidInput(f"not one atom like '(on a b)': {exc.message}",
                           hint="facts and goal atoms are parenthesised: (predicate arg ...)") from None
    if len(forms) != 1 or not forms[0].items:
        raise InvalidInput(f"not one atom like '(on a b)': {text[:80]!r}",
                           hint="facts and goal atoms are parenthesised: (predicate arg ...)")
    return forms[0]


def _spelled(node: Node, head: bool = False) -> str:
    """A node in the shared spelling: predicates through ``canonical_predicate``, names through
    ``tapas_mcp.vocab.normalise`` with ``-``; numbers, keywords, ``?variables`` and ``-`` as written."""
    if isinstance(node, SList):
        return "(" + " ".join(_spelled(x, i == 0) for i, x in enumerate(node.items)) + ")"
    t = node.text
    if NUMBER_RE.match(t) or t in FORMULA_KEYWORDS or not tokens(t):
        return t
    if t.startswith("?"):
        return "?" + normalise(t, "-")
    return canonical_predicate(t) if head else normalise(t, "-")


def _plain(text: str) -> tuple[str, list[str]] | None:
    """(head, args) of a plain atom in the shared spelling; None for a compound formula (raises
    InvalidInput when the text is not one atom)."""
    node = _read_atom(text)
    if flat_atom(node) is None:
        return None
    head, *args = (_spelled(x, i == 0) for i, x in enumerate(node.items))
    return head, args


def world_atom(pddl_atom: str) -> str:
    """``"(On_Table  A)"`` -> ``"(on-table a)"``: the spelling shared by goal atoms and world facts.

    Lower case, ``_`` -> ``-``, single spaces, and predicates in the worlds' own spelling
    (``ontable``/``on_table`` -> ``on-table``, ``hand_empty``/``arm-empty`` -> ``handempty``,
    ``is_open`` -> ``is-open``). ``(not ...)`` and other connectives are kept.
    """
    if not isinstance(pddl_atom, str):
        raise InvalidInput(f"an atom must be text, not {type(pddl_atom).__name__}")
    if len(pddl_atom) > MAX_FACT_CHARS:
        raise InvalidInput(f"atom longer than {MAX_FACT_CHARS} characters")
    return _spelled(_read_atom(pddl_atom))


# ------------------------------------------------------------------------------ PDDL model view
@dataclass
class _Model:
    dom_src: Source
    prob_src: Source
    predicates: dict[str, list[list[str] | None]]  # name -> per parameter: allowed types (None: any)
    functions: set[str]
    parent: dict[str, str]
    objects: dict[str, str]  # name -> type
    init_node: SList | None
    goal_node: SList
    root: SList
    init_items: list = field(default_factory=list)


def _read_model(domain: str, problem: str, max_bytes: int) -> _Model:
    dsrc = Source(clean_text(domain, "domain", max_bytes), "domain")
    psrc = Source(clean_text(problem, "problem", max_bytes), "problem")
    d = parse_domain(dsrc)
    p = parse_problem(psrc)
    preds = {a.text: [decl_type(x) for x in decls] for a, decls, _ in d.predicates}
    parent = {t.name.text: t.type.text for t in d.types if isinstance(t.type, Atom)}
    objects = {o.name.text: (o.type.text if isinstance(o.type, Atom) else "object") for o in d.constants}
    objects.update({o.name.text: (o.type.text if isinstance(o.type, Atom) else "object") for o in p.objects})
    init = goal = None
    for sec in p.root.items[2:]:
        if isinstance(sec, SList) and sec.head() == ":init":
            init = sec
        elif isinstance(sec, SList) and sec.head() == ":goal":
            goal = sec
    assert goal is not None  # parse_problem requires a goal
    return _Model(dsrc, psrc, preds, {a.text for a, _, _ in d.functions}, parent, objects, init, goal, p.root,
                  list(init.items[1:]) if init else [])


def _goal_atoms(m: _Model) -> tuple[list[tuple[str, list[str]]], list[tuple[str, list[str]]], list[str]]:
    pos: list[tuple[str, list[str]]] = []
    neg: list[tuple[str, list[str]]] = []
    other: list[str] = []
    for n in (c for node in m.goal_node.items[1:] for c in conjuncts(node)):
        parts = flat_atom(n)
        if parts and parts[0] in m.predicates:
            pos.append(parts)
            continue
        if isinstance(n, SList) and n.head() == "not" and len(n.items) == 2:
            inner = flat_atom(n.items[1])
            if inner and inner[0] in m.predicates:
                neg.append(inner)
                continue
        other.append(m.prob_src.snippet(n))
    return pos, neg, other


def _fmt(head: str, args: list[str]) -> str:
    return "(" + " ".join([head, *args]) + ")"


def _model_predicate(m: _Model, pred: str) -> ModelPredicate:
    """The model's predicate as the goal check and the extension matcher read it: its name, the
    types of its parameters, its atoms in the initial state and the objects each parameter ranges over."""
    sig = m.predicates[pred] or []
    initial = [args for args in (flat_atom(n) for n in m.init_items) if args and args[0] == pred]
    domain = [[o for o, t in m.objects.items() if allowed is None or any(subtype(t, a, m.parent) for a in allowed)]
              for allowed in sig]
    return ModelPredicate(name=pred, types=[t for ts in sig for t in ts or []], initial=[a for _, a in initial],
                          domain=domain)


async def model_goal_atoms(rt: Runtime, workspace: str) -> GoalAtoms:
    """Positive / negative goal atoms of the workspace's current model, normalised with :func:`world_atom`."""
    rt.store.get(workspace)
    source, d, p, _ = await model_pddl(rt, workspace)
    m = _read_model(d, p, rt.settings.max_pddl_bytes)
    pos, neg, other = _goal_atoms(m)
    preds = {canonical_predicate(h): _model_predicate(m, h) for h, _ in pos + neg}
    spelling = {world_atom(_fmt(h, a)): _fmt(h, a) for h, a in pos + neg}
    return GoalAtoms(workspace=workspace, source=source, atoms=[world_atom(_fmt(h, a)) for h, a in pos],
                     negative=[world_atom(_fmt(h, a)) for h, a in neg], unmapped=other, predicates=preds,
                     spelling=spelling)


# ------------------------------------------------------------------------------ re-planning
def _detect_worlds(heads: set[str]) -> set[str]:
    """Which world(s) the facts come from: worlds with a predicate only they observe, else the shared ones."""
    distinctive = set()
    for w, preds in WORLD_FACT_PREDICATES.items():
        others = set().union(*(p for o, p in WORLD_FACT_PREDICATES.items() if o != w))
        if heads & (preds - others):
            distinctive.add(w)
    return distinctive


def _vocabulary(heads: set[str], world: str | None) -> set[str]:
    if world is not None:
        if world not in WORLD_FACT_PREDICATES:
            raise InvalidInput(f"unknown world {world!r}", hint=f"worlds: {', '.join(WORLD_FACT_PREDICATES)}")
        return set(WORLD_FACT_PREDICATES[world])
    worlds = _detect_worlds(heads)
    if worlds:
        return set().union(*(WORLD_FACT_PREDICATES[w] for w in worlds))
    # only predicates every world shares (on, holding, handempty): observe exactly those seen
    return heads & set.intersection(*(set(p) for p in WORLD_FACT_PREDICATES.values()))


class _ObjectIndex:
    """World object names -> model objects: exact (case, ``_``/``-``), the kitchen's aliases, VirtualHome
    ids (``fridge_305``), and model names that contain the world's name as a word (``red_block`` for
    the world's ``red``, as the executor maps them); the predicate's parameter types pick among them."""

    def __init__(self, objects: dict[str, str], parent: dict[str, str]) -> None:
        self.objects = objects
        self.parent = parent
        self.exact: dict[str, list[str]] = {}
        self.loose: dict[str, list[str]] = {}
        for name in objects:
            n, words = normalise(name, "-"), tokens(name)
            self.exact.setdefault(n, []).append(name)
            keys = {_OBJECT_ALIASES.get(n, n)} | {_OBJECT_ALIASES.get(t, t) for t in words if len(t) >= 2}
            if len(words) > 1 and words[-1].isdigit():  # VirtualHome-style ids: fridge_305
                base = "-".join(words[:-1])
                keys.add(_OBJECT_ALIASES.get(base, base))
            for k in keys - {n}:
                self.loose.setdefault(k, []).append(name)

    def _fits(self, obj: str, allowed: list[str] | None) -> bool:
        return allowed is None or any(subtype(self.objects[obj], t, self.parent) for t in allowed)

    def find(self, world_name: str, allowed: list[str] | None = None) -> tuple[str | None, str | None]:
        n = normalise(world_name, "-")
        key = _OBJECT_ALIASES.get(n, n)
        for cands in (self.exact.get(n, []), self.exact.get(key, []), self.loose.get(key, [])):
            typed = [c for c in cands if self._fits(c, allowed)]
            if len(typed) == 1:
                return typed[0], None
            if len(typed) > 1:
                return None, f"the world's object {world_name} matches several model objects ({', '.join(typed)})"
        near = self.exact.get(n, []) + self.exact.get(key, []) + self.loose.get(key, [])
        if near:
            c = near[0]
            return None, f"{c} is a {self.objects[c]}, the predicate wants {' or '.join(allowed or ['object'])}"
        return None, f"the model has no object {world_name}"


def _check_facts(facts: object) -> list[str]:
    if not isinstance(facts, list) or not all(isinstance(f, str) for f in facts):
        raise InvalidInput("facts must be a list of atoms as text, e.g. ['(on a b)', '(handempty)']")
    if not facts:
        raise InvalidInput("no facts given", hint="pass the world's facts (get_world_state or a skill result)")
    if len(facts) > MAX_FACTS:
        raise InvalidInput(f"{len(facts)} facts; at most {MAX_FACTS}")
    return facts


@dataclass
class _Mapping:
    atoms: list[tuple[str, list[str]]]
    dropped: list[str]
    notes: list[str]
    heads: set[str]
    other_arity: set[str] = field(default_factory=set)  # model predicates the world uses with another arity
    world_pred: dict[str, str] = field(default_factory=dict)  # model predicate -> the world's (vocabulary)
    extensions: dict[str, Extension] = field(default_factory=dict)  # model predicate -> its match by extension


def _world_of(facts: list[str], world: str | None) -> str | None:
    """The world the facts come from: the given one, else the one recognised from the facts."""
    if world is not None:
        return world
    heads = set()
    for f in facts:
        try:
            parts = _plain(f)
        except InvalidInput:
            continue
        if parts is not None:
            heads.add(parts[0])
    found = _detect_worlds(heads)
    return next(iter(found)) if len(found) == 1 else None


@dataclass
class _Reference:
    """The world in the state the model's initial state describes (after the reset): its object
    kinds and facts, for correspondences by extension."""

    view: WorldView
    facts: list[str]


def _model_vocabulary(m: _Model, world: str | None, ref: _Reference | None = None,
                      extensions: dict[str, Extension] | None = None) -> dict[str, list[str]]:
    """World predicate -> the model predicates that stand for it: by spelling, else (for a model
    predicate the world does not name) by name tokens and argument types (``on_surface`` -> ``on``),
    else, with a reference state ``ref``, by extension (each member of a union stands for it; the
    matches are put in ``extensions``)."""
    by_canon: dict[str, list[str]] = {}
    known = WORLD_FACT_PREDICATES.get(world or "", frozenset())
    by_tokens: dict[str, list[str]] = {}
    found: dict[str, Extension] = {}
    for pred, sig in m.predicates.items():
        canon = canonical_predicate(pred)
        if world is not None and canon not in known:
            types = [t for ts in sig or [] for t in ts or []]
            wp, _ = match_predicate(world, pred, len(sig or []), type_words=types)
            if wp is not None and wp != "near":  # the agent's place stays the model's: the executor walks
                by_tokens.setdefault(wp, []).append(pred)
                continue
            ext = extension_of(ref.view, _model_predicate(m, pred), ref.facts)[0] if (
                wp is None and ref is not None and ref.view.world == world) else None
            if ext is not None and "near" not in {w for _, w in ext.members}:
                found[pred] = ext
                continue
        by_canon.setdefault(canon, []).append(pred)
    taken = set(by_canon) | set(by_tokens)
    claims = [w for ext in found.values() for w in {w for _, w in ext.members}]
    for pred, ext in found.items():  # a union stands for all its members or for none
        members = {w for _, w in ext.members}
        if members & taken or any(claims.count(w) > 1 for w in members):  # another predicate stands for one
            by_canon.setdefault(canonical_predicate(pred), []).append(pred)
            continue
        for w in members:
            by_tokens.setdefault(w, []).append(pred)
        if extensions is not None:
            extensions[pred] = ext
    for wp, preds in by_tokens.items():  # a predicate spelled like the world's comes first
        if wp in by_canon:  # not observed then: its atoms stay the model's
            for p in preds:
                by_canon.setdefault(canonical_predicate(p), []).append(p)
        else:
            by_canon[wp] = preds
    return by_canon


def _map_facts(m: _Model, facts: list[str], world: str | None = None, ref: _Reference | None = None) -> _Mapping:
    extensions: dict[str, Extension] = {}
    by_canon = _model_vocabulary(m, _world_of(facts, world), ref, extensions)
    objs = _ObjectIndex(m.objects, m.parent)
    out = _Mapping([], [], [], set(), set(), {p: w for w, ps in by_canon.items() for p in ps}, extensions)
    seen: set[tuple[str, tuple[str, ...]]] = set()
    for fact in facts:
        parts = _plain(fact)
        if parts is None:
            out.dropped.append(fact)
            out.notes.append(f"{fact}: not a plain atom")
            continue
        head, args = parts
        out.heads.add(head)
        cands = by_canon.get(head, [])
        if not cands and head == "on-table" and len(args) == 1 and "on" in by_canon:
            table, _ = objs.find("table")
            if table is not None:  # the model says (on x table) where the tabletop says (on-table x)
                head, args, cands = "on", [args[0], "table"], by_canon["on"]
        if not cands:
            out.dropped.append(fact)
            out.notes.append(f"{fact}: the model has no predicate {head}")
            continue
        if len(cands) > 1:
            out.dropped.append(fact)
            out.notes.append(f"{fact}: several model predicates match ({', '.join(cands)})")
            continue
        pred = cands[0]
        sig = m.predicates[pred]
        ext = extensions.get(pred)
        if ext is not None and ref is not None and ext.world_predicate(args, ref.view.accepts) != head:
            out.dropped.append(fact)
            out.notes.append(f"{fact}: {pred} is {ext.label()} by extension; {head} does not fit here")
            continue
        if len(sig) != len(args):
            out.dropped.append(fact)
            out.notes.append(f"{fact}: {pred} takes {len(sig)} argument(s) in the model")
            out.other_arity.add(pred)
            continue
        mapped: list[str] = []
        why = None
        for a, allowed in zip(args, sig):
            obj, err = objs.find(a, allowed)
            if obj is None:
                why = err
                break
            mapped.append(obj)
        if why:
            out.dropped.append(fact)
            out.notes.append(f"{fact}: {why}")
            continue
        key = (pred, tuple(mapped))
        if key not in seen:
            seen.add(key)
            out.atoms.append((pred, mapped))
    return out


def _init_entry(m: _Model, node) -> tuple[str | None, str]:
    """(predicate name or None for numeric/other, compact text) of one :init entry."""
    text = m.prob_src.snippet(node)
    parts = flat_atom(node)
    if parts and parts[0] in m.predicates:
        return parts[0], text
    if isinstance(node, SList) and node.head() == "not" and len(node.items) == 2:
        inner = flat_atom(node.items[1])
        if inner and inner[0] in m.predicates:
            return inner[0], text
    return None, text


def _new_problem(m: _Model, init_lines: list[str]) -> str:
    text = m.prob_src.text
    block = "(:init\n" + "".join(f"    {a}\n" for a in init_lines) + " )"
    if m.init_node is not None:
        return text[:m.init_node.start] + block + text[m.init_node.end:]
    return text[:m.goal_node.start] + block + "\n " + text[m.goal_node.start:]


async def replan_from_facts(rt: Runtime, workspace: str, facts: list[str], *, planner: str = "auto",
                            timeout_s: float | None = None, world: str | None = None,
                            reset_facts: list[str] | None = None, kinds: dict[str, str] | None = None,
                            ) -> ReplanResult:
    """Solve the workspace's model again from the observed ``facts`` (see the module docstring).

    ``world`` (``tabletop``/``kitchen``) names the predicates the world observes; by default it is
    recognised from the facts. ``reset_facts`` and ``kinds`` (world object -> kind): the world in
    the state the model's initial state describes (after its reset), for predicates that
    correspond by extension only. The model's artifacts are not rewritten; a solved plan is recorded in
    the workspace (``plan_id``, message "re-planned from observed world facts").
    """
    started = time.perf_counter()
    facts = _check_facts(facts)
    rt.store.get(workspace)
    source, d, p, versions = await model_pddl(rt, workspace)
    try:
        m = _read_model(d, p, rt.settings.max_pddl_bytes)
    except PDDLError as exc:
        return ReplanResult(workspace=workspace, status="error",
                            reason=f"the model's PDDL does not read: {exc.message}",
                            elapsed_s=time.perf_counter() - started)
    ref = None
    if reset_facts is not None and kinds is not None:
        name = _world_of(list(reset_facts), world)
        if name is not None:
            ref = _Reference(WorldView(world=name, skills=[], kinds=dict(kinds)), [world_atom(f) for f in reset_facts])
    mp = _map_facts(m, facts, world, ref)
    vocab = _vocabulary(mp.heads, world)
    # a predicate the world reports with another arity means something else in the model: keep its atoms
    mapped_preds = {pred for pred, _ in mp.atoms}
    observed = {pred for pred in m.predicates if mp.world_pred.get(pred, canonical_predicate(pred)) in vocab
                and (pred not in mp.other_arity or pred in mapped_preds)}
    observed |= mapped_preds

    kept: list[str] = []
    old_observed: list[tuple[str, list[str]]] = []
    kept_known: set[str] = set()  # objects whose state a kept atom of a differently-shaped world predicate gives
    for node in m.init_items:
        pred, text = _init_entry(m, node)
        if pred is not None and pred in observed:
            parts = flat_atom(node)
            if parts:
                old_observed.append(parts)
            continue
        kept.append(text)
        parts = flat_atom(node)
        if pred in mp.other_arity and parts:
            kept_known.update(parts[1])
    new_atoms = [_fmt(h, a) for h, a in mp.atoms]
    base = dict(workspace=workspace, init_atoms=new_atoms + kept, kept_static=kept, dropped_facts=mp.dropped,
                observed_predicates=sorted(observed), notes=mp.notes)

    def done(status: str, reason: str | None = None, **kw) -> ReplanResult:
        return ReplanResult(status=status, reason=reason, elapsed_s=time.perf_counter() - started, **base, **kw)

    if not mp.atoms:
        return done("unmappable", "none of the world's facts maps onto the model's predicates and objects "
                    f"(dropped: {'; '.join(mp.notes[:5])})")
    # objects whose state the model tracks with observed predicates must be visible in the facts
    pos, neg, _ = _goal_atoms(m)
    tracked = {args[0] for h, args in old_observed + pos + neg if h in observed and args}
    visible = {a for _, args in mp.atoms for a in args} | kept_known
    missing = sorted(tracked - visible)
    if missing:
        world_objs = sorted({x for f in facts for x in (flat_atom(_read_atom(f)) or ("", []))[1]})
        return done("unmappable", f"the model's object(s) {', '.join(missing)} appear in none of the world's facts "
                    f"(world objects: {', '.join(world_objs[:20])}); their observed state is unknown")

    problem = _new_problem(m, base["init_atoms"])
    try:
        result = await api.solve_pddl(rt.pool, rt.settings, d, problem, planner=planner, timeout_s=timeout_s)
    except TapasError as exc:
        return done("error", f"the re-planning problem was rejected: {exc.message}")
    status = result.status
    if status != "solved":
        mapped_status = status if status in ("unsolvable", "timeout") else "error"
        return done(mapped_status, result.message or f"planner status {status}", planner=result.planner)
    result.message = (f"{REPLAN_MESSAGE} {len(facts)} observed world facts ({len(new_atoms)} mapped, "
                      f"{len(kept)} static atoms kept)" + (f"; {result.message}" if result.message else ""))
    plan_id = rt.store.record_plan(workspace, result.model_dump(mode="json"), versions, origin=source)
    return done("solved", steps=list(result.plan), plan_id=plan_id, planner=result.planner)
