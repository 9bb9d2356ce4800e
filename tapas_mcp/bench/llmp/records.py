"""What a run is asked (:class:`LLMPOptions`) and what one record holds: its schema and categories, and
the LLM-mode calls' fields (:class:`Run`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_mcp.bench.common import ModelConfig, ScriptBook, by_agent, formulation_fields, usage_totals, without_check
from tapas_mcp.errors import TapasError
from tapas_mcp.llm.exceptions import LLMError

__all__ = ["CATEGORIES", "MAX_RECORDED_STEPS", "PROG", "SCHEMA", "LLMPOptions", "Run", "classify_error"]

PROG = "tapas-mcp bench llmp"
SCHEMA = "tapas-bench-llmp/1"

CATEGORIES = ("ok", "formulation_error", "unsolvable", "invalid_plan", "unmappable", "budget", "timeout", "llm_error")
#: generated plan steps kept in a record (for --rejudge)
MAX_RECORDED_STEPS = 5000


@dataclass
class LLMPOptions:
    domains: list[str] | None = None  # None: every domain of the data folder
    problems: list[int] | None = None  # None: every problem of each domain
    stage: str = "both"
    repetitions: int = 2
    configs: list[ModelConfig] = field(default_factory=list)
    workers: int = 1
    timeout_s: float = 60.0
    record_timeout_s: float = 1800.0
    out: Path = Path("bench-llmp")
    data: Path | None = None
    gt_domain: bool = False
    #: stage 2 on each stage-1 domain as generated (the paper's protocol), not on its shared domain
    frozen_domain: bool = False
    probe: str = "example"
    user: str = "defaults"
    script: ScriptBook | None = None
    retry: tuple[str, ...] = ()
    report: bool = True
    quiet: bool = False


def _adaptation_counts(adaptations: list[dict]) -> dict[str, int]:
    out = {"applied": 0, "rejected": 0, "failed": 0, "refused_recursion_limit": 0}
    for a in adaptations:
        out[a.get("decision", "failed")] = out.get(a.get("decision", "failed"), 0) + 1
    return out


def _critic_iterations(stages: list[dict]) -> int:
    return sum(int(s.get("iterations") or 0) for s in stages)


class Run:
    """Accumulates what one record's LLM-mode calls did (usage, stages, adaptations); the usage of
    the plan-intent check's calls also on its own (``check=True``)."""

    def __init__(self) -> None:
        self.usages: list[dict] = []
        self.check_usages: list[dict] = []
        self.stages: list[dict] = []
        self.adaptations: list[dict] = []
        self.notes: list[str] = []

    def add(self, result: Any, *, check: bool = False) -> None:
        self.usages.append(result.llm_usage.model_dump(mode="json"))
        if check:
            self.check_usages.append(self.usages[-1])
        self.stages += [s.model_dump(mode="json", exclude={"diff"}) for s in result.stages]
        self.adaptations += [a.model_dump(mode="json", exclude={"diff"}) for a in result.adaptations]
        self.notes += list(result.notes)

    def add_error(self, exc: BaseException) -> None:
        u = (getattr(exc, "details", None) or {}).get("llm_usage")
        if isinstance(u, dict):
            self.usages.append(u)

    def fields(self) -> dict[str, Any]:
        usage = usage_totals(self.usages)
        agents = by_agent(self.usages)
        check = usage_totals(self.check_usages)
        check_cost = {"calls": check["calls"], "tokens": check["total_tokens"]}
        return {
            "llm_calls": usage["calls"],
            "tokens": usage["total_tokens"],
            "llm_usage": usage,
            "llm_by_agent": agents,
            "intent_check_cost": check_cost,
            "without_check": without_check(usage["calls"], usage["total_tokens"], agents, check_cost),
            **formulation_fields(self.stages),
            "critic_iterations": _critic_iterations(self.stages),
            "fix_rounds": sum(int(s.get("fix_rounds") or 0) for s in self.stages),
            "upstream_requests": _adaptation_counts(self.adaptations),
            "adaptations": [{k: a.get(k) for k in ("tool", "requester", "decision", "reason", "arguments")}
                            for a in self.adaptations][:20],
            "stages": [{k: s.get(k) for k in ("stage", "agent", "status", "version", "iterations", "critic_scores",
                                              "fix_rounds", "note")} for s in self.stages][:30],
            "agent_notes": self.notes[:20],
        }


def classify_error(exc: BaseException) -> tuple[str, str]:
    if isinstance(exc, LLMError):
        return "llm_error", f"{exc.code}: {exc.message}"
    if isinstance(exc, TapasError):
        return "formulation_error", f"{exc.code}: {exc.message}"
    return "formulation_error", f"{type(exc).__name__}: {exc}"[:500]
