"""The data the mapping works on and returns: a problem's facts, a ground truth, a plan's renaming.

Plain pydantic models (JSON-ready), no UP objects: :class:`ProblemFacts` is read from PDDL text
(:func:`tapas_mcp.planning.mapping.facts.facts_from_pddl`), :class:`GroundTruthInfo` from a parsed
ground truth (:func:`tapas_mcp.planning.mapping.facts.ground_truth_info`).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.results import PlanStep

__all__ = ["ActionMapping", "GroundTruthInfo", "PlanMapping", "ProblemFacts"]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ProblemFacts(_M):
    """The facts of one problem, read from its PDDL (names lower-cased, as PDDL compares them).

    ``objects``: object (constants included) -> type; ``parents``: type -> parent; ``predicates``:
    predicate -> declared argument types; ``init``/``goal``: atoms ``[predicate, *args]`` (the
    initial state's true atoms and numeric assignments; the goal's positive atoms).
    """

    objects: dict[str, str] = Field(default_factory=dict)
    parents: dict[str, str | None] = Field(default_factory=dict)
    predicates: dict[str, list[str]] = Field(default_factory=dict)
    init: list[list[str]] = Field(default_factory=list)
    goal: list[list[str]] = Field(default_factory=list)


class GroundTruthInfo(_M):
    """What the mapping needs from a ground-truth domain + problem (original PDDL names).

    ``actions``: action -> alternatives of parameter type lists (several when an ``either``
    parameter was expanded); ``objects``: object (constants included) -> type; ``parents``:
    type -> parent type (``None`` at the root); ``facts``: the problem's facts (structural
    mapping; ``None``: names only).
    """

    actions: dict[str, list[list[str]]]
    objects: dict[str, str]
    parents: dict[str, str | None] = Field(default_factory=dict)
    facts: ProblemFacts | None = None

    def is_a(self, typ: str, of: str) -> bool:
        seen = set()
        t: str | None = typ
        while t is not None and t not in seen:
            if t == of:
                return True
            seen.add(t)
            t = self.parents.get(t)
        return of == "object"

    def fits(self, obj: str, typ: str) -> bool:
        return obj in self.objects and self.is_a(self.objects[obj], typ)


class ActionMapping(_M):
    """How one generated action maps: onto ``gt_action``; ``order[j]`` is the generated argument
    index for ground-truth parameter j, or ``None`` when filled with ``fill[j]``."""

    action: str
    gt_action: str
    order: list[int | None]
    fill: dict[int, str] = Field(default_factory=dict)
    name_match: str = Field(description="'exact' (normalised) or 'tokens'")


class PlanMapping(_M):
    """One candidate renaming of a plan (``ok``) or why none exists (``reason``)."""

    ok: bool
    steps: list[PlanStep] = Field(default_factory=list, description="the plan in ground-truth names")
    actions: dict[str, ActionMapping] = Field(default_factory=dict)
    objects: dict[str, str] = Field(default_factory=dict, description="generated object -> ground-truth object")
    reason: str | None = None
    method: str = Field(default="names", description="'names' or 'structure' (some objects mapped by facts)")
    object_why: dict[str, str] = Field(default_factory=dict, description="generated object -> why it maps so")
    dropped: dict[str, str] = Field(default_factory=dict, description="generated object -> why it was dropped")
    predicates: dict[str, str] = Field(default_factory=dict, description="generated predicate -> 'gt(order)'")
    facts_matched: str | None = Field(default=None, description="generated facts that are ground-truth facts")

    def describe(self) -> dict[str, Any]:
        """Compact, JSON-ready: {generated action: 'gt(order)'}, the renamed objects and why."""
        acts = {}
        for a, m in self.actions.items():
            order = ",".join("*" if i is None else str(i) for i in m.order)
            acts[a] = f"{m.gt_action}({order})" + (" ~tokens" if m.name_match == "tokens" else "")
        out: dict[str, Any] = {"method": self.method, "actions": acts,
                               "objects": {k: v for k, v in self.objects.items() if k != v}}
        if self.method == "structure":
            out |= {"objects_why": self.object_why, "predicates": self.predicates,
                    "facts_matched": self.facts_matched}
        if self.dropped:
            out["dropped"] = self.dropped
        return out
