"""What CI's two smoke scripts share (.ci/wheel_smoke.py: the wheel at the locked versions;
.ci/newest_smoke.py: the newest versions pyproject.toml allows): PASS/FAIL lines, timed commands,
a user's environment, a fresh venv, and the checks both make of an installed ``tapas-mcp``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements.lock"


class Checks:
    """PASS/FAIL lines under one prefix; ``failures`` collects what failed, with its detail text."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.failures: list[str] = []
        self.details: dict[str, str] = {}

    def say(self, text: str) -> None:
        print(f"{self.prefix}: {text}", flush=True)

    def check(self, ok: bool, what: str, detail: str = "") -> None:
        self.say(f"{'PASS' if ok else 'FAIL'} {what}" + (f" ({detail})" if detail and not ok else ""))
        if not ok:
            self.failures.append(what)
            self.details[what] = detail

    def run(self, cmd: list[str], *, cwd: Path, env: dict[str, str], timeout: float,
            input: str | None = None) -> subprocess.CompletedProcess:  # noqa: A002 - subprocess's name
        t = time.perf_counter()
        out = subprocess.run(cmd, cwd=str(cwd), env=env, capture_output=True, text=True, timeout=timeout, input=input)
        shown = " ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))
        self.say(f"{shown[:160]} -> rc {out.returncode} in {time.perf_counter() - t:.1f} s")
        return out


KEEP_HELP = "work in this directory and keep it (default: a temp dir, removed)"


def work_root(keep: str | None, prefix: str, checks: Checks) -> Path:
    """The work directory: ``keep`` (``--keep``, kept afterwards) or a fresh temp dir (0700), never
    inside the checkout (the installed product must not see the source tree)."""
    root = Path(keep or tempfile.mkdtemp(prefix=prefix)).resolve()
    if root == REPO or REPO in root.parents:
        sys.exit(f"{checks.prefix}: the work directory must be outside the source tree")
    root.mkdir(parents=True, exist_ok=True)
    return root


def user_env(home: Path) -> dict[str, str]:
    """The environment of a user who installed the package: no TAPAS_* settings, no PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TAPAS_", "PYTHON", "VIRTUAL_ENV"))}
    env["TAPAS_HOME"] = str(home)
    return env


def new_venv(path: Path) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    return path


def data(res) -> dict:
    """A tool result's structured content, else its text (an error's ToolError JSON) as ``{"text": ...}``."""
    sc = getattr(res, "structured_content", None)
    return sc if sc is not None else {"text": "".join(getattr(c, "text", "") for c in res.content)}


def check_demo(checks: Checks, venv: Path, work: Path, env: dict[str, str]) -> None:
    out = checks.run([str(venv / "bin" / "tapas-mcp"), "demo"], cwd=work, env=env, timeout=900)
    checks.check(out.returncode == 0 and "valid plan, executed in the tabletop world (success)" in out.stdout,
                 "tapas-mcp demo", out.stdout[-1500:] + out.stderr[-1500:])
    checks.check("pybullet build time" not in out.stderr + out.stdout, "the demo prints no pybullet banner")


async def check_memory(checks: Checks, client) -> None:
    """store_memory then recall_memory by meaning (NOTES.md §3: the fridge pair) over ``client``."""
    res = await client.call_tool("store_memory", {
        "summary": "for problems involving the fridge, close the fridge afterwards"})
    checks.check(not res.is_error and data(res).get("count") == 1, "store_memory", json.dumps(data(res))[:800])
    res = await client.call_tool("recall_memory", {
        "query": "When the task uses the refrigerator, shut its door at the end"})
    hits = data(res).get("memories") or []
    checks.check(not res.is_error and data(res).get("retrieved") == 1
                 and "fridge" in ((hits[0].get("entry") or {}).get("summary") or ""),
                 "recall_memory finds it by meaning", json.dumps(data(res))[:800])
