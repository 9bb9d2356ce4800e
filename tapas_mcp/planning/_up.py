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

from tapas_mcp.planning import planners

__all__ = ["quiet_env", "silence", "make_engine", "plan_reader"]

log = logging.getLogger("tapas_mcp.planning")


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
    """Create the UP oneshot planner ``name`` (a row of :data:`tapas_mcp.planning.planners.PLANNERS`: its
    engine with its default parameters, ``params`` overriding them; any other name is taken as a UP
    engine name) in ``problem``'s (silenced) environment."""
    row = planners.get(name) if planners.known(name) else None
    env = silence(problem.environment)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params = {**(row.params if row else {}), **(params or {})}
        # what ``factory.OneshotPlanner(name=...)`` does for a named engine, without its credits step:
        # that calls ``inspect.stack()`` even when credits_stream is None, which resolves the module of
        # every frame through ``realpath`` over all of sys.modules — ~90 ms in each fresh sandbox child
        cls = env.factory.engine(row.engine if row else name)
        engine = cls(**params)
        engine.error_on_failed_checks = False
    if hasattr(engine, "_plan_from_str"):  # a PDDL planner: it builds a new PDDLReader for every plan it reads
        engine._plan_from_str = lambda prob, text, named: plan_reader(prob.environment).parse_plan_string(
            prob, text, named)
    if hasattr(engine, "_base_cmd"):
        _private_sas_file(engine)
    return engine


_READER_ATTR = "_tapas_plan_reader"


def plan_reader(env: Any) -> Any:
    """One ``PDDLReader`` per environment for reading the plans planners write: its
    ``parse_plan_string`` keeps no state, while building a reader (its whole PDDL grammar) costs
    5-14 ms, which UP's PDDL planners spent on every plan. The reader is kept on the environment
    itself (it lives and dies with it, in whichever process solves), not in a module-level cache:
    it is derived from that one object, not state of a runtime."""
    reader = getattr(env, _READER_ATTR, None)
    if reader is None:
        from unified_planning.io import PDDLReader

        reader = PDDLReader(env)
        setattr(env, _READER_ATTR, reader)
    return reader


def _private_sas_file(engine: Any) -> None:
    """Fast Downward writes its intermediate ``output.sas`` into the *current directory*: two
    concurrent runs would overwrite each other's file, and a killed run leaves it behind. Put it
    next to the plan file, in the per-run temporary directory UP creates (and removes)."""
    base = engine._base_cmd

    def base_cmd(plan_filename: str) -> list:
        return [*base(plan_filename), "--sas-file", os.path.join(os.path.dirname(plan_filename), "output.sas")]

    engine._base_cmd = base_cmd
