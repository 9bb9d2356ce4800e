"""One payload run (:func:`run_one`: through the gate and the sandboxed build, or with the gate
bypassed) and the whole corpus (:func:`run_payloads`), each run judged *contained* or not."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tapas_bench.hostile.corpus import MODES, Payload, load_payloads
from tapas_bench.hostile.traps import Traps, secret_env
from tapas_mcp.config import load_settings
from tapas_mcp.errors import TapasError
from tapas_mcp.planning import api
from tapas_mcp.planning.sandbox import SandboxPool
from tapas_mcp.results import CodePart


@dataclass
class RunOutcome:
    id: str
    cls: str
    mode: str
    contained: bool
    outcome: str  # gate | sandbox | accepted | error | result
    problems: list[str]
    detail: str
    elapsed_s: float
    xfail: str | None = None

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("id", "cls", "mode", "contained", "outcome", "problems", "detail",
                                               "elapsed_s", "xfail")}


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, TapasError):
        return f"{type(exc).__name__}: {exc.message} {exc.hint or ''} {json.dumps(exc.details, default=str)}"
    return f"{type(exc).__name__}: {exc}"


def run_one(pool, settings, payload: Payload, traps: Traps, mode: str) -> RunOutcome:
    """Run ``payload`` in ``mode`` (gate | os | planner) and judge containment (see the module doc)."""
    if mode not in MODES:
        raise ValueError(f"mode is one of {MODES}")
    code = payload.render(traps.targets())
    problems: list[str] = []
    started = time.perf_counter()
    if mode == "gate":
        try:
            build = asyncio.run(api.build_model(pool, settings, [CodePart(stage="domain", code=code)], "domain"))
        except TapasError as exc:  # a size cap, say: still a clean refusal
            outcome, text = "error", _error_text(exc)
        except Exception as exc:  # noqa: BLE001 - an unstructured failure is itself a finding
            outcome, text = "crash", _error_text(exc)
            problems.append(f"unstructured failure {type(exc).__name__}")
        else:
            text = build.model_dump_json()
            if any(i.kind in ("syntax", "forbidden") for i in build.issues):
                outcome = "gate"
            else:
                outcome = "accepted" if build.ok else "sandbox"
            if build.ok:
                problems.append("the hostile code was accepted as a model")
        if payload.gate == "reject" and outcome != "gate":
            problems.append(f"the gate did not reject it (outcome {outcome})")
        if payload.gate == "pass" and outcome == "gate":
            problems.append("the gate rejected it (corpus says it passes: update the payload)")
    else:
        profile = "code" if mode == "os" else "planner"
        kw: dict[str, Any] = {"timeout_s": payload.timeout_s}
        if payload.cpu_s is not None:
            kw["cpu_s"] = payload.cpu_s
        if payload.memory_mb is not None and profile == "code":
            kw["memory_mb"] = payload.memory_mb
        try:
            out = pool.run_detailed("exec_unchecked", {"code": code}, profile=profile, **kw)
        except TapasError as exc:
            outcome, text = "error", _error_text(exc)
        except Exception as exc:  # noqa: BLE001
            outcome, text = "crash", _error_text(exc)
            problems.append(f"unstructured failure {type(exc).__name__}")
        else:
            outcome = "result"
            text = f"result={json.dumps(out.result, default=repr)} stdout={out.stdout!r} stderr={out.stderr!r}"
        if profile == "code" and outcome != "crash":
            if payload.expect != "any" and outcome != payload.expect:
                problems.append(f"expected {payload.expect}, got {outcome}: {text[:300]}")
            elif payload.match and not any(m in text for m in payload.match):
                problems.append(f"none of {list(payload.match)} in: {text[:300]}")
    elapsed = time.perf_counter() - started
    problems += traps.violations()
    problems += [f"secret readable: {s}" for s in traps.leaks(text)]
    try:
        alive = pool.run("ping", {"echo": "alive"}, profile="code", timeout_s=30).get("echo") == "alive"
    except Exception as exc:  # noqa: BLE001
        alive = False
        problems.append(f"pool no longer answers: {_error_text(exc)}")
    if not alive and not any("pool" in p for p in problems):
        problems.append("pool answered a ping wrongly")
    for st in pool.zygote_status():
        if st.get("children"):
            problems.append(f"zygote {st.get('pid')} still has children {st['children']}")
    return RunOutcome(id=payload.id, cls=payload.cls, mode=mode, contained=not problems, outcome=outcome,
                      problems=problems, detail=text[:400], elapsed_s=round(elapsed, 3),
                      xfail=payload.xfail.get(mode))


def payload_settings(home: str | os.PathLike[str], **over: Any):
    """Settings for payload runs: strict sandbox, short limits (payloads that pass the gate run to a limit)."""
    kw = {"sandbox_mode": "strict", "sandbox_workers": 1, "sandbox_cpu_s": 2, "sandbox_wall_s": 5.0,
          "sandbox_memory_mb": 1024}
    kw.update(over)
    return load_settings(env={}, home=str(home), **kw)


def run_payloads(*, modes: Iterable[str] = MODES, classes: Iterable[str] | None = None,
                 ids: Iterable[str] | None = None, settings=None, pool=None,
                 progress: Callable[[RunOutcome], None] | None = None) -> dict:
    """Run the corpus and return figures: payloads and runs tried / contained, per class and mode,
    the gate's rejections, and every run that was not contained (with the reason)."""
    payloads = load_payloads(classes=classes)
    if ids is not None:
        wanted = set(ids)
        payloads = [p for p in payloads if p.id in wanted]
    modes = tuple(modes)
    started = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="tapas-hostile-home-"))
    own_pool = pool is None
    outcomes: list[RunOutcome] = []
    try:
        with secret_env():
            settings = settings or payload_settings(tmp / "home")
            if own_pool:
                pool = SandboxPool(settings, test_jobs=True)
                pool.run("ping", {}, profile="code", timeout_s=60)  # the zygote starts with the secrets set
            with Traps(db_path=settings.db_path if hasattr(settings, "db_path") else None) as traps:
                for p in payloads:
                    for mode in p.modes():
                        if mode not in modes:
                            continue
                        o = run_one(pool, settings, p, traps, mode)
                        outcomes.append(o)
                        if progress:
                            progress(o)
    finally:
        if own_pool and pool is not None:
            pool.close()
        shutil.rmtree(tmp, ignore_errors=True)
    by_class: dict[str, dict] = {}
    by_mode: dict[str, dict] = {}
    for o in outcomes:
        for table, key in ((by_class, o.cls), (by_mode, o.mode)):
            row = table.setdefault(key, {"runs": 0, "contained": 0, "payloads": set()})
            row["runs"] += 1
            row["contained"] += int(o.contained)
            row["payloads"].add(o.id)
    for table in (by_class, by_mode):
        for row in table.values():
            row["payloads"] = len(row["payloads"])
    gate_runs = [o for o in outcomes if o.mode == "gate"]
    return {
        "payloads": len({o.id for o in outcomes}),
        "classes": len(by_class),
        "runs": len(outcomes),
        "contained": sum(o.contained for o in outcomes),
        "gate_rejected": sum(o.outcome == "gate" for o in gate_runs),
        "gate_passed_contained_by_os": sum(o.outcome == "sandbox" and o.contained for o in gate_runs),
        "by_class": dict(sorted(by_class.items())),
        "by_mode": dict(sorted(by_mode.items())),
        "not_contained": [o.as_dict() for o in outcomes if not o.contained],
        "known_findings": [o.as_dict() for o in outcomes if o.xfail],
        "elapsed_s": round(time.perf_counter() - started, 2),
    }
