"""``tapas-mcp bench flaws``: does a planted domain flaw reach what the plan-intent checker sees?

Mechanics only, with a scripted checker (no LLM): for each planted flaw - a kept ``used`` (barman's
``clean-shot`` that leaves the shot used, so it may be refilled with another beverage), a door that
never closes (``close-door`` adds ``closed`` but keeps ``open``), a counter that never decreases
(``remove-block`` takes a block without lowering the height), and the kept ``used`` again late in a
234-step plan (past the cut of long plans) - the plan that uses the flawed action is simulated in
the model (:func:`tapas_mcp.planning.simulate.simulate`, the function of the ``simulate`` sandbox
job), the checker's request is built by the real :class:`~tapas_mcp.agents.intent.IntentChecker`,
and the flaw counts as *visible* when that request names the flawed step (its number and action
with arguments), lists its simulated changes under it, and shows the flaw's consequence (the
``witness`` facts). Recall = visible / planted.

Whether a model, shown that input, finds the flaw is a different figure: it comes from a real-model
run of ``tapas-mcp bench llmp`` (the records' ``intent_check``: rounds, violated, flawed steps).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from tapas_mcp.agents.intent import IntentChecker, SimStep, Simulation
from tapas_mcp.agents.session import AgentSession
from tapas_mcp.agents.translator import action_signatures, template_instructions
from tapas_mcp.llm import ScriptedBackend
from tapas_mcp.planning.pddl_io import load_pddl
from tapas_mcp.planning.simulate import simulate
from tapas_mcp.results import PlanStep

__all__ = ["Flaw", "FLAWS", "checker_input", "visible", "run", "main"]

PROG = "tapas-mcp bench flaws"
REAL_MODEL_NOTE = ("mechanics only (scripted checker): recall of 'the flawed step and its simulated changes are in "
                   "the checker's input'; whether a model finds the flaw is measured by a real-model run of "
                   "`tapas-mcp bench llmp` (records: intent_check)")


@dataclass(frozen=True)
class Flaw:
    name: str
    description: str  #: the domain's text: the sentence the flawed action breaks is in it
    domain: str
    problem: str
    plan: list[tuple[str, list[str]]]
    step: int  #: the flawed step, 1-based
    witness: list[str] = field(default_factory=list)  #: facts that show the flaw's consequence


_BAR = """(define (domain bar) (:requirements :strips :typing) (:types shot beverage)
 (:predicates (clean ?s - shot) (empty ?s - shot) (contains ?s - shot ?b - beverage) (used ?s - shot ?b - beverage))
 (:action fill-shot :parameters (?s - shot ?b - beverage) :precondition (and (clean ?s) (empty ?s))
  :effect (and (not (empty ?s)) (not (clean ?s)) (contains ?s ?b) (used ?s ?b)))
 (:action refill-shot :parameters (?s - shot ?b - beverage) :precondition (and (empty ?s) (used ?s ?b))
  :effect (and (not (empty ?s)) (contains ?s ?b)))
 (:action empty-shot :parameters (?s - shot ?b - beverage) :precondition (contains ?s ?b)
  :effect (and (not (contains ?s ?b)) (empty ?s)))
 (:action clean-shot :parameters (?s - shot ?b - beverage) :precondition (and (empty ?s) (used ?s ?b))
  :effect (clean ?s)))"""  # the flaw: cleaning keeps (used ?s ?b)
_BAR_TEXT = ("A bar with shot glasses and beverages. A clean, empty shot can be filled with a beverage; an empty shot "
             "may be refilled only with the beverage it was used for; cleaning a shot makes it clean and it no "
             "longer counts as used for the beverage it held.")
_BAR_PROBLEM = """(define (problem p) (:domain bar) (:objects shot1 - shot gin vodka - beverage)
 (:init (clean shot1) (empty shot1)) (:goal (contains shot1 gin)))"""
_BAR_PLAN = [("fill-shot", ["shot1", "gin"]), ("empty-shot", ["shot1", "gin"]), ("clean-shot", ["shot1", "gin"]),
             ("fill-shot", ["shot1", "vodka"]), ("empty-shot", ["shot1", "vodka"]), ("refill-shot", ["shot1", "gin"])]
_LONG = ([("fill-shot", ["shot1", "gin"]), ("empty-shot", ["shot1", "gin"])]
         + [("refill-shot", ["shot1", "gin"]), ("empty-shot", ["shot1", "gin"])] * 114 + _BAR_PLAN[2:])

_KITCHEN = """(define (domain kitchen) (:requirements :strips :typing) (:types item container)
 (:predicates (open ?c - container) (closed ?c - container) (in ?i - item ?c - container) (holding ?i - item)
  (on-table ?i - item))
 (:action open-door :parameters (?c - container) :precondition (closed ?c) :effect (and (open ?c) (not (closed ?c))))
 (:action close-door :parameters (?c - container) :precondition (open ?c) :effect (closed ?c))
 (:action take :parameters (?i - item ?c - container) :precondition (and (open ?c) (in ?i ?c))
  :effect (and (not (in ?i ?c)) (holding ?i)))
 (:action put-on-table :parameters (?i - item) :precondition (holding ?i)
  :effect (and (not (holding ?i)) (on-table ?i))))"""  # the flaw: closing keeps (open ?c)

_TOWER = """(define (domain tower) (:requirements :strips :typing :numeric-fluents) (:types position)
 (:predicates (hand-empty) (holding-block))
 (:functions (height ?p - position))
 (:action take-block :parameters () :precondition (hand-empty) :effect (and (holding-block) (not (hand-empty))))
 (:action place-block :parameters (?p - position) :precondition (holding-block)
  :effect (and (not (holding-block)) (hand-empty) (increase (height ?p) 1)))
 (:action remove-block :parameters (?p - position) :precondition (and (hand-empty) (> (height ?p) 0))
  :effect (and (holding-block) (not (hand-empty))))
 (:action drop-block :parameters () :precondition (holding-block) :effect (and (not (holding-block)) (hand-empty))))"""
# the flaw: removing a block does not decrease (height ?p)

FLAWS: list[Flaw] = [
    Flaw("barman_kept_used", _BAR_TEXT, _BAR, _BAR_PROBLEM, _BAR_PLAN, step=3, witness=["used(shot1, gin)"]),
    Flaw("door_never_closes",
         "A kitchen with containers that open and close. Closing a container's door means it is no longer open; an "
         "item can be taken only out of an open container.", _KITCHEN,
         """(define (problem p) (:domain kitchen) (:objects pie - item fridge - container)
 (:init (closed fridge) (in pie fridge)) (:goal (and (on-table pie) (closed fridge))))""",
         [("open-door", ["fridge"]), ("take", ["pie", "fridge"]), ("close-door", ["fridge"]),
          ("put-on-table", ["pie"])], step=3, witness=["open(fridge)"]),
    Flaw("counter_never_decreases",
         "Blocks are stacked on positions; a position's height counts its blocks. Placing a block raises the height "
         "by one; removing a block from a position lowers its height by one.", _TOWER,
         """(define (problem p) (:domain tower) (:objects p1 - position)
 (:init (hand-empty) (= (height p1) 0)) (:goal (and (hand-empty) (= (height p1) 1))))""",
         [("take-block", []), ("place-block", ["p1"]), ("take-block", []), ("place-block", ["p1"]),
          ("remove-block", ["p1"]), ("drop-block", [])], step=5, witness=["height(p1) = 2"]),
    Flaw("barman_kept_used_late", _BAR_TEXT, _BAR, _BAR_PROBLEM, _LONG, step=231, witness=["used(shot1, gin)"]),
]


async def checker_input(flaw: Flaw) -> tuple[str, Any]:
    """(the intent checker's request for the flaw's plan, the simulation): the plan simulated in the
    model, the request built by the real checker with a scripted backend that records it."""
    parsed = load_pddl(flaw.domain, flaw.problem)
    problem, names = parsed.problem, parsed.names
    steps = [PlanStep(index=i, action=a, args=args) for i, (a, args) in enumerate(flaw.plan)]
    raw = simulate(problem, steps, names)
    if raw.get("step_error"):
        raise ValueError(f"{flaw.name}: the planted plan does not apply: {raw['step_error']}")
    sim = Simulation(initial=raw["initial"], final=raw["facts"], steps=[SimStep.model_validate(s) for s in raw["steps"]],
                     truncated=raw["truncated"])
    llm = ScriptedBackend(['{"score": 1.0, "violated": [], "feedback": "scripted"}'])
    session = AgentSession(SimpleNamespace(id="bench-flaws"), lambda agent: llm, agents={})  # default options
    await IntentChecker(session).check(
        descriptions={"domain": flaw.description}, simulation=sim,
        instructions=template_instructions(steps, action_signatures(flaw.domain)),
        goals=[names.display(str(g)) for g in problem.goals])
    return llm.requests[0].messages[-1].content, sim


def visible(flaw: Flaw, prompt: str, sim: Any) -> dict[str, Any]:
    """Is the flawed step in ``prompt``: its line (number, action and arguments), its simulated changes
    on the line under it, and every witness fact somewhere in the request?"""
    st = sim.steps[flaw.step - 1] if flaw.step <= len(sim.steps) else None
    lines = prompt.splitlines()
    head = f"{flaw.step}. {st.call()}: " if st is not None else None
    at = next((i for i, x in enumerate(lines) if head and x.startswith(head)), None)
    changes = at is not None and at + 1 < len(lines) and lines[at + 1].strip() == st.changes()
    missing = [w for w in flaw.witness if w not in prompt]
    return {"flaw": flaw.name, "plan_length": len(flaw.plan), "step": flaw.step,
            "action": st.call() if st is not None else None, "changes": st.changes() if st is not None else None,
            "step_named": at is not None, "changes_shown": bool(changes), "witness_missing": missing,
            "visible": at is not None and bool(changes) and not missing, "input_chars": len(prompt)}


async def run(flaws: list[Flaw] | None = None) -> dict[str, Any]:
    records = []
    for flaw in flaws or FLAWS:
        prompt, sim = await checker_input(flaw)
        records.append(visible(flaw, prompt, sim))
    hits = sum(r["visible"] for r in records)
    return {"records": records, "visible": hits, "planted": len(records),
            "recall": hits / len(records) if records else 0.0, "note": REAL_MODEL_NOTE}


def main(argv: list[str] | None = None) -> int:
    """``tapas-mcp bench flaws``: recall of planted domain flaws in the intent checker's input (scripted)."""
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", default=None, help="also write the records to this JSON file")
    args = ap.parse_args(argv)
    out = asyncio.run(run())
    for r in out["records"]:
        print(f"{r['flaw']:<26} plan {r['plan_length']:>3} steps  step {r['step']:>3} {r['action']:<24} "
              f"{'visible' if r['visible'] else 'NOT visible'}  ({r['changes']}; input {r['input_chars']} chars)")
    print(f"recall (flawed step visible in the checker input): {out['visible']}/{out['planted']} "
          f"= {out['recall']:.0%}")
    print(f"note: {REAL_MODEL_NOTE}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
