"""Solver-debugger (paper §IV-A): retrieve UP documentation for a failure, ask the LLM for a fix.

Pure functions; the caller supplies the LLM backend and the retriever and decides what to do with
the proposal (apply it as a new workspace version, re-run, loop up to a limit):

* :func:`describe_failure` - a readable failure text (code issues, planner status, validation);
* :func:`failure_query` - the retrieval query made from a failure (error messages first);
* :func:`relaxed_unreachable_goals` - for an unsolvable classical problem, the goal atoms that
  stay false under delete relaxation (so the LLM gets facts, not just "unsolvable");
* :func:`propose_fix` - retrieve passages, prompt the LLM (``resources/prompts/debugger.*.md``),
  and return a :class:`FixProposal` (the new code of one part, all parts with the fix applied, a
  unified diff, the passages used and the rationale); async and cancellable (the retrieval runs
  in a worker thread, the LLM call goes through :func:`~tapas_mcp.agents.turns.converse` with the
  ``propose_fix`` tool, whose schema is derived from :class:`ProposeFix`).
"""

from __future__ import annotations

import difflib
import json
import logging
import re
from typing import Any, Iterable, Protocol

import anyio
from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp.agents.prompts import render
from tapas_mcp.agents.turns import AgentLLM, Tool, Toolbox, ToolResult, Transcript, converse
from tapas_mcp.errors import InvalidInput
from tapas_mcp.llm import Message
from tapas_mcp.planning.analysis import relaxed_unreachable_goals
from tapas_mcp.results import (STAGES, CodeIssue, CodePart, ErrorInfo, ModelBuild, SolveResult, Stage,
                               ValidationResult)

__all__ = [
    "Failure",
    "PassageUse",
    "FixProposal",
    "RetrieverLike",
    "describe_failure",
    "failure_query",
    "relaxed_unreachable_goals",
    "propose_fix",
    "ProposeFix",
]

log = logging.getLogger("tapas_mcp.agents.debugger")

MAX_PASSAGE_CHARS = 1600


class RetrieverLike(Protocol):
    """What the debugger needs from a retriever (:class:`tapas_mcp.rag.index.Retriever`)."""

    def search(self, query: str, k: int = 3) -> list[Any]: ...


class Failure(BaseModel):
    """What went wrong: code issues, a planner result, a validation result, and analysis facts."""

    model_config = ConfigDict(extra="forbid")

    issues: list[CodeIssue] = Field(default_factory=list)
    solve: SolveResult | None = None
    validation: ValidationResult | None = None
    facts: list[str] = Field(default_factory=list, description="analysis, e.g. 'goal atom on(a, b) is unreachable (relaxed)'")
    note: str | None = Field(default=None, description="free text, e.g. user feedback")

    @classmethod
    def from_build(cls, build: Any) -> "Failure":
        """From a :class:`~tapas_mcp.results.ModelBuild` (or its JSON): its blocking issues first, warnings after."""
        from tapas_mcp.planning.model.common import is_warning  # lazy: planning.model loads unified_planning (~1 s)

        b = build if isinstance(build, ModelBuild) else ModelBuild.model_validate(build)
        return cls(issues=sorted(b.issues, key=is_warning))

    @classmethod
    def from_solve(cls, result: Any, problem: Any = None, *, unreachable: list[str] | None = None) -> "Failure":
        """From a :class:`~tapas_mcp.results.SolveResult`; an unsolvable result gets the
        relaxed-reachability facts, computed from the UP ``problem`` (:func:`relaxed_unreachable_goals`)
        or given as ``unreachable`` (e.g. by the sandbox job of the same name)."""
        r = result if isinstance(result, SolveResult) else SolveResult.model_validate(result)
        facts: list[str] = []
        missing: list[str] | None = None
        if r.status == "unsolvable" and (problem is not None or unreachable is not None):
            missing = unreachable if unreachable is not None else relaxed_unreachable_goals(problem)
            if missing:
                facts = [f"goal atom {a} is unreachable even ignoring delete effects (no action sequence can make it true)" for a in missing]
            elif missing == []:
                facts = ["every goal atom is reachable when delete effects are ignored: the goals conflict, or preconditions/deletes block them"]
        # goals unreachable even ignoring deletes are a proof by themselves; else say the planner only gave up
        if r.status == "unsolvable" and not r.proven and not missing:
            facts.append(f"not proven unsolvable: {r.planner or 'the planner'} gave up without a plan (its search is "
                         "incomplete); a plan may exist")
        v = r.validation if (r.validation is not None and r.validation.valid is False) else None
        return cls(solve=r, validation=v, facts=facts)


class PassageUse(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str
    title: str
    score: float
    cited: bool = Field(description="the LLM said it used this passage")


class FixProposal(BaseModel):
    """The debugger's answer."""

    model_config = ConfigDict(extra="forbid")

    ok: bool = Field(description="a usable code change was proposed")
    stage: Stage | None = Field(default=None, description="the part that changes")
    code: str | None = Field(default=None, description="the complete new code of that part")
    parts: list[CodePart] = Field(default_factory=list, description="all parts with the fix applied")
    diff: str = ""
    rationale: str = ""
    passages: list[PassageUse] = Field(default_factory=list)
    query: str = Field(default="", description="the retrieval query")
    error: ErrorInfo | None = None


class ProposeFix(BaseModel):
    """Propose the corrected code of one part (the complete new code of that part)."""

    stage: Stage = Field(description="the part to replace")
    code: str = Field(description="the complete corrected code of that part")
    rationale: str = Field(description="cause and fix in one or two sentences")
    passages_used: list[str] = Field(default_factory=list, description="ids of the passages the fix is based on")


# -- failure text and query -----------------------------------------------------------------


def _issue_line(i: CodeIssue) -> str:
    where = f"{i.part}" + (f" line {i.line}" if i.line else "")
    s = f"[{i.kind}] {where}: {i.message}"
    if i.source_line:
        s += f"\n    source: {i.source_line}"
    if i.hint:
        s += f"\n    hint: {i.hint}"
    return s


def describe_failure(f: Failure) -> str:
    """The failure as text for the prompt."""
    lines: list[str] = []
    for i in f.issues:
        lines.append(_issue_line(i))
    if f.solve is not None:
        s = f.solve
        lines.append(f"planner status: {s.status}" + (f" (planner {s.planner})" if s.planner else ""))
        if s.message:
            lines.append(f"planner message: {s.message}")
        if s.error is not None:
            lines.append(f"planner error [{s.error.code}]: {s.error.message}")
        if s.features:
            lines.append("problem features: " + ", ".join(s.features))
        if s.validation is not None and f.validation is None:
            f = f.model_copy(update={"validation": s.validation})
    if f.validation is not None and f.validation.valid is False:
        v = f.validation
        lines.append(f"plan validation failed: {v.reason or 'invalid plan'}")
        if v.failed_step is not None:
            lines.append(f"first failing step: {v.failed_step}")
        if v.unsatisfied_goals:
            lines.append("unsatisfied goals: " + ", ".join(v.unsatisfied_goals))
    lines.extend(f"fact: {x}" for x in f.facts)
    if f.note:
        lines.append(f"note: {f.note}")
    return "\n".join(lines) or "no failure details were given"


def failure_query(f: Failure, max_chars: int = 600) -> str:
    """The retrieval query: the blocking error messages first (warnings last), then status text."""
    from tapas_mcp.planning.model.common import is_warning  # lazy: as in Failure.from_build

    parts: list[str] = []
    issues = sorted(f.issues, key=lambda i: is_warning(i))
    for i in issues[:3]:
        parts.append(i.message)
    if f.solve is not None and f.solve.status != "solved":
        s = f.solve
        parts.append(f"planner {s.status}" + (f": {s.message}" if s.message else ""))
        if s.error is not None:
            parts.append(s.error.message)
        if s.features:
            parts.append("features " + " ".join(s.features))
    v = f.validation or (f.solve.validation if f.solve is not None else None)
    if v is not None and v.valid is False:
        parts.append(f"plan validation failed: {v.reason or ''}")
    parts.extend(f.facts[:2])
    if f.note:
        parts.append(f.note)
    return " | ".join(p.strip() for p in parts if p and p.strip())[:max_chars]


# -- relaxed reachability -------------------------------------------------------------------


# -- the LLM step ---------------------------------------------------------------------------


def _numbered(code: str) -> str:
    return "\n".join(f"{i:4d} | {line}" for i, line in enumerate(code.splitlines(), 1))


def _json_in(text: str) -> dict | None:
    """The fix of a reply given as JSON text instead of a tool call."""
    m = re.search(r"```json\s*(\{.*?\})\s*```", text, re.S) or re.search(r"(\{.*\})", text, re.S)
    if m:
        try:
            data = json.loads(m.group(1))
            if isinstance(data, dict):
                return data.get("arguments", data) if data.get("tool") else data
        except ValueError:
            pass
    return None


def _default_stage(f: Failure, parts: dict[str, CodePart]) -> Stage:
    for i in f.issues:
        if i.part in parts:
            return i.part  # type: ignore[return-value]
    return "domain"


async def propose_fix(
    parts: Iterable[CodePart | dict],
    failure: Failure,
    llm: Any,
    retriever: RetrieverLike | None,
    *,
    k: int = 3,
    agent: str = "debugger",
) -> FixProposal:
    """Ask the LLM for one concrete code correction, grounded in retrieved passages.

    ``parts``: the current code parts. ``llm``: an :class:`~tapas_mcp.agents.turns.AgentLLM` (or a
    backend, then accounted as ``agent``). ``retriever``: anything with ``search(query, k)`` returning
    hits with ``id``, ``title``, ``text``, ``score`` (None: no retrieval). LLM errors and unusable
    replies come back as ``ok=False`` with ``error`` set, never as exceptions.
    """
    by_stage: dict[str, CodePart] = {}
    for p in parts:
        p = p if isinstance(p, CodePart) else CodePart.model_validate(p)
        by_stage[p.stage] = p
    if not by_stage:
        raise InvalidInput("the debugger needs the code parts of the model")
    query = failure_query(failure)
    hits = (list(await anyio.to_thread.run_sync(lambda: retriever.search(query, k=k)))
            if (retriever is not None and query) else [])
    passages_txt = "\n\n".join(f"[{h.id}] {h.text[:MAX_PASSAGE_CHARS]}" for h in hits) or "(none retrieved)"
    parts_txt = "\n\n".join(f"### part `{st}`\n```python\n{_numbered(by_stage[st].code)}\n```" for st in STAGES if st in by_stage)
    user = render("debugger.user", FAILURE=describe_failure(failure), PARTS=parts_txt, PASSAGES=passages_txt)
    uses = [PassageUse(id=h.id, title=h.title, score=float(h.score), cited=False) for h in hits]
    base = FixProposal(ok=False, passages=uses, query=query, parts=list(by_stage.values()))
    transcript = Transcript(messages=[Message.user(user)])

    async def fix(args: ProposeFix) -> ToolResult:
        return ToolResult("received", stop=True, value=(args.model_dump(), ""))

    async def text_reply(resp: Any) -> tuple[dict | None, str]:
        return _json_in(resp.text or ""), resp.text or ""

    async def unusable_call() -> tuple[dict | None, str]:  # not a valid propose_fix: its raw arguments
        call = next(m for m in reversed(transcript.messages) if m.tool_calls)
        raw = next((c.arguments for c in call.tool_calls if c.name == "propose_fix"), None)
        return (dict(raw) if raw is not None else _json_in(call.content)), call.content

    if not isinstance(llm, AgentLLM):
        llm = AgentLLM(llm, agent)
    try:
        data, reply = await converse(llm, Message.system(render("debugger.system")), transcript,
                                     Toolbox.of([Tool("propose_fix", ProposeFix, fix)]), tool_choice="propose_fix",
                                     on_reply=text_reply, after_tools=unusable_call)
    except Exception as exc:  # noqa: BLE001 - LLM failures are data
        info = exc.to_info() if hasattr(exc, "to_info") else ErrorInfo(code="llm_error", message=f"{type(exc).__name__}: {exc}")
        return base.model_copy(update={"error": info})
    code = (data or {}).get("code")
    if not isinstance(code, str) or not code.strip():
        return base.model_copy(update={"error": ErrorInfo(code="debugger_no_fix", message="the LLM did not propose code",
                                                          hint="retry, or fix the code by hand", details={"reply": reply[:500]})})
    code = re.sub(r"^```(?:python)?\s*\n|\n```\s*$", "", code.strip()) + "\n"
    stage = data.get("stage") if data.get("stage") in STAGES else _default_stage(failure, by_stage)
    old = by_stage.get(stage)
    old_code = old.code if old is not None else ""
    diff = "".join(difflib.unified_diff(old_code.splitlines(True), code.splitlines(True), f"a/{stage}.py", f"b/{stage}.py"))
    if not diff:
        return base.model_copy(update={"stage": stage, "code": code, "rationale": str(data.get("rationale") or ""),
                                       "error": ErrorInfo(code="debugger_no_change", message="the proposed code is identical to the current code")})
    cited = {str(x) for x in data.get("passages_used") or []}
    for u in uses:
        u.cited = u.id in cited
    new_parts = [CodePart(stage=st, code=code if st == stage else by_stage[st].code) for st in STAGES if st in by_stage or st == stage]
    return FixProposal(ok=True, stage=stage, code=code, parts=new_parts, diff=diff, rationale=str(data.get("rationale") or ""),
                       passages=uses, query=query)
