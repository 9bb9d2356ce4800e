"""A package installed where uid 65534 cannot enter (a venv under a 0700 home, a ``mktemp -d``
folder): sandboxed code jobs drop to that uid and must need nothing from the install location
afterwards. Regression: every submission failed with ``cannot import name 'landlock'``.

The package is copied into a 0700 directory and imported from there (the dependencies stay where
they are); a model is built and a plan is solved through the real pool. Root only (as root the job
child changes its uid; otherwise there is no uid change to test)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import tapas_mcp

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="the uid change happens only as root")

SCRIPT = textwrap.dedent('''
    import json, anyio
    import tapas_mcp
    from tapas_mcp.config import load_settings
    from tapas_mcp.planning import api
    from tapas_mcp.planning.sandbox import SandboxPool
    from tapas_mcp.results import CodePart

    DOMAIN = """
    from unified_planning.shortcuts import *
    Robot = UserType("Robot")
    Room = UserType("Room")
    at = Fluent("at", BoolType(), r=Robot, x=Room)
    move = InstantaneousAction("move", r=Robot, a=Room, b=Room)
    move.add_precondition(at(move.parameter("r"), move.parameter("a")))
    move.add_effect(at(move.parameter("r"), move.parameter("a")), False)
    move.add_effect(at(move.parameter("r"), move.parameter("b")), True)
    problem = Problem("p")
    problem.add_fluent(at, default_initial_value=False)
    problem.add_action(move)
    """
    INIT = """
    r1 = Object("r1", Robot); k = Object("kitchen", Room); h = Object("hall", Room)
    problem.add_objects([r1, k, h])
    problem.set_initial_value(at(r1, k), True)
    """
    GOAL = "problem.add_goal(at(r1, h))\\n"

    async def main():
        s = load_settings({"TAPAS_SANDBOX_MODE": "strict"})
        pool = SandboxPool(s)
        try:
            parts = [CodePart(stage="domain", code=DOMAIN), CodePart(stage="initial_state", code=INIT),
                     CodePart(stage="goal", code=GOAL)]
            build = await api.build_model(pool, s, parts, "goal")
            out = {"package": tapas_mcp.__file__, "ok": build.ok,
                   "issues": [i.message[:300] for i in build.issues][:3]}
            if build.ok:
                res = await api.solve_pddl(pool, s, build.domain_pddl, build.problem_pddl, "fast-downward")
                out |= {"status": res.status, "plan": [st.text() for st in res.plan]}
            print(json.dumps(out))
        finally:
            pool.close()

    anyio.run(main)
''')


def test_jobs_run_when_the_package_lives_in_a_0700_directory(tmp_path: Path):
    private = tmp_path / "home"
    private.mkdir(mode=0o700)
    os.chmod(private, 0o700)
    pkg = Path(tapas_mcp.__file__).parent
    shutil.copytree(pkg, private / "tapas_mcp", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("resources", "skills"):  # an editable checkout keeps the data beside the package
        if (pkg.parent / name).is_dir() and not (private / "tapas_mcp" / name).exists():
            shutil.copytree(pkg.parent / name, private / name)
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(private), "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["package"].startswith(str(private))  # the copy was used, not the checkout
    assert out["ok"], out["issues"]
    assert out["status"] == "solved" and out["plan"] == ["move(r1, kitchen, hall)"], out
