"""Shared helpers around unified-planning (UP): a quiet environment, engine construction.

Nothing here prints to stdout: every UP :class:`~unified_planning.environment.Environment` we hand
out has ``credits_stream = None`` (UP otherwise prints an engine credits banner to stdout on each
planner creation), and the process-global default environment is silenced the same way.
"""

from __future__ import annotations

import logging
import os
import warnings
from typing import Any

__all__ = ["quiet_env", "silence", "make_engine", "ENGINE_NAMES", "ENGINE_PARAMS", "HMAX_SEARCH"]

log = logging.getLogger("tapas_mcp.planning")

# planner names we expose -> UP factory engine names
ENGINE_NAMES = {
    "fast-downward": "fast-downward",
    "fast-downward-opt": "fast-downward-opt",
    "fast-downward-hmax": "fast-downward",
    "enhsp": "enhsp",
    "tamer": "tamer",
}

#: Eager best-first search ordered by h^max, ties broken by g + h^FF. Unlike lama-first it copes
#: with dead-end-heavy domains (all 20 LLM+P floortile problems, where lama-first needs > 2 min on p04).
HMAX_SEARCH = "eager(tiebreaking([hmax(),sum([g(),ff()])]))"

#: default UP engine parameters of our named planners (explicit engine_params override them)
ENGINE_PARAMS: dict[str, dict] = {
    "fast-downward-hmax": {"fast_downward_search_config": HMAX_SEARCH},
}


def silence(env: Any) -> Any:
    """Make ``env`` quiet (no credits banner on stdout) and return it."""
    env.credits_stream = None
    return env


def quiet_env(fresh: bool = False) -> Any:
    """Return a quiet UP environment.

    By default this is UP's process-global environment, silenced. It must be the global one: UP
    1.3's PDDLReader builds ``MinimizeActionCosts`` without passing its environment, so parsing a
    domain with ``:action-costs`` in any other environment fails with "Expression has a different
    environment" (found on floortile). ``fresh=True`` builds a new environment (not for PDDL
    with action costs).
    """
    from unified_planning.environment import Environment, get_environment

    if fresh:
        return silence(Environment())
    return silence(get_environment())


def make_engine(problem: Any, name: str, **params: Any) -> Any:
    """Create the UP oneshot planner ``name`` in ``problem``'s (silenced) environment."""
    env = silence(problem.environment)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params = {**ENGINE_PARAMS.get(name, {}), **(params or {})}
        engine = env.factory.OneshotPlanner(name=ENGINE_NAMES.get(name, name), params=params or None)
    if hasattr(engine, "_base_cmd"):
        _private_sas_file(engine)
    return engine


def _private_sas_file(engine: Any) -> None:
    """Fast Downward writes its intermediate ``output.sas`` into the *current directory*: two
    concurrent runs would overwrite each other's file, and a killed run leaves it behind. Put it
    next to the plan file, in the per-run temporary directory UP creates (and removes)."""
    base = engine._base_cmd

    def base_cmd(plan_filename: str) -> list:
        return [*base(plan_filename), "--sas-file", os.path.join(os.path.dirname(plan_filename), "output.sas")]

    engine._base_cmd = base_cmd
