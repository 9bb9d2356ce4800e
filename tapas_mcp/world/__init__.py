"""Skill worlds (pybullet) run in their own processes; the server uses :class:`WorldManager`.

Importing this package does not import pybullet (only the world processes do).
"""

from tapas_mcp.world.manager import WORLDS, WorldError, WorldManager
from tapas_mcp.world.models import ERROR_CODES, SkillInfo, SkillResult, WorldState
from tapas_mcp.world.tasks import COLOUR_TOWER_GOAL, PAPER_TASK_GOAL, PAPER_TASK_PLAN, SIZE_TOWER_GOAL

__all__ = ["WORLDS", "WorldError", "WorldManager", "ERROR_CODES", "SkillInfo", "SkillResult", "WorldState",
           "PAPER_TASK_PLAN", "PAPER_TASK_GOAL", "SIZE_TOWER_GOAL", "COLOUR_TOWER_GOAL"]
