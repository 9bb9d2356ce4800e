"""Execution cost per step (issue 15): LLM calls per step and seconds per step of ``execute_plan``
on three tasks, with an LLM configured and deterministic-only (``use_llm=False``), side by side.

Tasks:

* ``demo tower`` — the demo's colour/size tower (UP code of ``resources/demo/colour_tower``), the
  tabletop world's ``custom`` scenario with the demo's blocks;
* ``knocked tower`` — the same, with red pushed off blue after it is stacked (the validator finds
  the goal missing, execution re-plans from the observed facts);
* ``kitchen task`` — the paper's task as a generated model states it (``resources/demo/kitchen_task``:
  ``walk(from, to)``, ``on_surface``, ``is_heated``) in the kitchen world.

With an LLM configured (``TAPAS_LLM_PROVIDER`` ...), the "llm" rows use it. Without one they use a
*stand-in* that counts the calls and decides nothing: asked as the executor it gives the step up
(``step_failed``), asked as the validator it judges no goal. Its rows measure how often execution
asks an LLM, never what a model would answer (they say ``llm: stand-in``).

:func:`bench_execution` returns the rows; :func:`lines` prints them. ``tapas-mcp bench system
--only execution`` runs it.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tapas_mcp import _data
from tapas_mcp.config import Settings
from tapas_mcp.results import STAGES

__all__ = ["TASKS", "bench_execution", "lines", "stand_in_backend"]

DEMO = _data.resources("demo", "colour_tower")
KITCHEN = _data.resources("demo", "kitchen_task")
TASKS = ("demo tower", "knocked tower", "kitchen task")


def stand_in_backend() -> Any:
    """A scripted LLM that counts calls and decides nothing (see the module docstring)."""
    # lazy: the agents, ops and world stack load when a bench runs, not for `bench --help`
    from tapas_mcp.llm import ScriptedBackend, tool_reply

    def reply(request):
        if request.agent == "executor":
            return tool_reply("step_failed", reason="stand-in LLM (no model configured): it decides nothing")
        if request.agent == "validator":
            return json.dumps({"verdict": "success", "feedback": "stand-in LLM: no judgement", "unverified": {}})
        return "stand-in"  # the translator: not JSON, so the template translation is used

    return ScriptedBackend(reply, model="stand-in")


async def _workspace(rt: Any, task: str) -> str:
    # lazy: the agents, ops and world stack load when a bench runs, not for `bench --help`
    from tapas_mcp.ops import planning_ops

    if task == "kitchen task":
        out = await planning_ops.solve(rt, domain_pddl=(KITCHEN / "domain.pddl").read_text(encoding="utf-8"),
                                       problem_pddl=(KITCHEN / "problem.pddl").read_text(encoding="utf-8"))
    else:
        ws = rt.store.create(task).id
        for stage in STAGES:
            rt.store.commit(ws, stage, (DEMO / f"{stage}.py").read_text(encoding="utf-8"), author="client")
        out = await planning_ops.solve(rt, workspace=ws)
    if out.result.status != "solved":
        raise RuntimeError(f"{task}: the model was not solved ({out.result.status}: {out.result.message})")
    return out.workspace


async def _run(rt: Any, wm: Any, task: str, ws: str, services: Any, seed: int) -> Any:
    import anyio

    # lazy: the agents, ops and world stack load when a bench runs, not for `bench --help`
    from tapas_mcp.cli.demo import DEMO_BLOCKS
    from tapas_mcp.ops import execution_ops

    use_llm = False if services is None else None
    if task == "kitchen task":
        return await execution_ops.execute_plan(rt, execution_ops.ExecutionRequest(
            workspace=ws, world="kitchen", seed=seed, storyboard=False, use_llm=use_llm), worlds=wm, services=services)
    knocked: list[bool] = []

    async def knock(rec) -> None:
        if task == "knocked tower" and not knocked and rec.step.startswith("stack(red"):
            knocked.append(True)
            await anyio.to_thread.run_sync(lambda: wm.disturb("tabletop", "red_block", [0, 0.8, 0]))

    request = execution_ops.ExecutionRequest(workspace=ws, world="tabletop", scenario="custom", seed=seed,
                                             options={"blocks": DEMO_BLOCKS}, storyboard=False, use_llm=use_llm)
    return await execution_ops.execute_plan(rt, request, worlds=wm, services=services, after_step=knock)


def _row(task: str, mode: str, runs: list[Any]) -> dict[str, Any]:
    steps = [r.metrics.steps_run for r in runs]
    calls = [r.metrics.llm_usage.calls for r in runs]
    grounded: dict[str, int] = {}
    for r in runs:
        for k, v in r.metrics.grounded_by.items():
            grounded[k] = grounded.get(k, 0) + v
    return {
        "task": task, "mode": mode, "runs": len(runs), "status": [r.status for r in runs],
        "steps": statistics.median(steps), "replans": statistics.median(len(r.replans) for r in runs),
        "llm_calls": statistics.median(calls),
        "translation_llm_calls": statistics.median(r.metrics.translation_usage.calls if r.metrics.translation_usage
                                                   else 0 for r in runs),
        "llm_calls_per_step": round(statistics.median(r.metrics.llm_calls_per_step for r in runs), 3),
        "s_per_step": round(statistics.median(r.metrics.s_per_step for r in runs), 3),
        "wall_s": round(statistics.median(r.metrics.wall_s for r in runs), 2),
        "grounded_by": grounded, "side_effects": sorted({c.text for r in runs for c in r.side_effects}),
    }


async def bench_execution(seeds: int = 1, *, tasks: tuple[str, ...] = TASKS, home: str | None = None,
                          settings: Settings | None = None,
                          log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Rows (task x mode) of LLM calls and seconds per step; ``llm`` says which LLM the llm rows used.

    ``settings``: the caller's (its LLM is the one the "llm" rows use; ``tapas-mcp bench system``
    passes the environment's); without them the defaults, so the stand-in. The runs keep their data
    under ``home`` (default: a temporary directory) with one sandbox worker."""
    # lazy: the agents, ops and world stack load when a bench runs, not for `bench --help`
    from tapas_mcp.ops.runtime import LLMServices, Runtime
    from tapas_mcp.world import WorldManager

    tmp = None
    if home is None:
        tmp = tempfile.TemporaryDirectory(prefix="tapas-bench-exec-")
        home = str(Path(tmp.name) / "home")
    base = settings if settings is not None else Settings()
    rt = Runtime.open(dataclasses.replace(base, home=Path(home), sandbox_workers=1),
                      worlds=WorldManager(timeout_s=120, quiet=True))
    wm = rt.worlds  # the runtime's (it closes them)
    try:
        real = rt.llm
        if real.configured:
            services, llm = real, "configured"
        else:
            stand_in = stand_in_backend()
            services, llm = LLMServices(lambda agent: stand_in, env={}), "stand-in"
        rows = []
        warm: set[str] = set()
        for task in tasks:
            world = "kitchen" if task == "kitchen task" else "tabletop"
            if world not in warm:  # the world process starts outside the timed runs
                await _run(rt, wm, task, await _workspace(rt, task), None, 0)
                warm.add(world)
            for mode, svc in (("llm", services), ("deterministic", None)):
                t = time.perf_counter()
                # a fresh workspace per run: execute_plan runs the workspace's latest plan, and a
                # re-planning records one
                runs = [await _run(rt, wm, task, await _workspace(rt, task), svc, seed) for seed in range(seeds)]
                rows.append(_row(task, mode, runs))
                if log:
                    log(f"[execution] {task} / {mode}: {time.perf_counter() - t:.1f} s")
        return {"llm": llm, "seeds": seeds, "rows": rows}
    finally:
        rt.close()
        if tmp is not None:
            tmp.cleanup()


def lines(section: dict[str, Any]) -> list[str]:
    """The rows side by side: per task, the llm and the deterministic-only run."""
    out = [f"[execution] execute_plan per step, {section['seeds']} seed(s); llm rows: {section['llm']} LLM"
           + (" (counts the calls, decides nothing)" if section["llm"] == "stand-in" else "")
           + f" (load {section.get('load_avg')})",
           f"  {'task':14s} {'mode':13s} {'steps':>5s} {'re-plans':>8s} {'LLM calls/step':>14s} {'s/step':>7s}  "
           "status; grounded by"]
    for r in section["rows"]:
        out.append(f"  {r['task']:14s} {r['mode']:13s} {r['steps']:5g} {r['replans']:8g} {r['llm_calls_per_step']:14.3f} "
                   f"{r['s_per_step']:7.3f}  {','.join(sorted(set(r['status'])))}; "
                   + ", ".join(f"{k} {v}" for k, v in sorted(r["grounded_by"].items())))
    effects = sorted({e for r in section["rows"] for e in r["side_effects"]})
    if effects:
        out.append("  side effects reported: " + "; ".join(effects))
    return out
