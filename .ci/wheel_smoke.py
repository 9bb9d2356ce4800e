"""CI: the product as a user installs it. Builds the wheel, installs it into a fresh venv outside the
source tree and runs it from an unrelated folder (no checkout on its path):

* ``tapas-mcp demo`` (client-authored model, numeric planner, the tabletop world) and no pybullet banner;
* ``tapas-mcp bench adapt --check-data`` (benchmark data inside the wheel), and ``bench llmp`` with
  scripted replies plus ``bench report`` when ``../shared/benchmarks/llmp`` is beside the checkout;
* ``tapas-mcp index`` (the debugger's corpus and shipped vectors);
* over MCP stdio against the installed server: ``store_memory`` / ``recall_memory`` (offline embeddings,
  tokenizer from the wheel), the kitchen world (``reset_world``, ``execute_skill``), the example
  resource, and LLM mode (``generate_domain`` from a description: prompts from the wheel) against a
  local fake OpenAI-compatible provider whose replies are scripted (wiring, not capability);
* ``tapas-mcp bench system`` says that the harness is not installed.

The wheel's dependencies are installed at the versions CI tested (``requirements.lock``, hash-checked),
then the wheel with ``--no-deps``, then ``pip check``. Run by ``.ci/run`` with the checkout's
interpreter: ``python .ci/wheel_smoke.py [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _smoke import KEEP_HELP, LOCK, REPO, Checks, check_demo, check_memory, data, new_venv, user_env, work_root  # noqa: E402

CHECKS = Checks("wheel-smoke")
check, run, FAILURES = CHECKS.check, CHECKS.run, CHECKS.failures


def build_and_install(root: Path, reuse: Path | None = None) -> Path:
    dist, venv = root / "dist", reuse or root / "venv"
    out = run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(REPO)], cwd=root,
              env=dict(os.environ), timeout=900)
    if out.returncode:
        sys.exit(f"wheel-smoke: building the wheel failed:\n{out.stderr[-4000:]}")
    (wheel,) = dist.glob("tapas_mcp-*.whl")
    pip = str(venv / "bin" / "pip")
    if reuse:  # a venv from an earlier run: only the wheel is replaced (dependencies as they are)
        steps = [[pip, "install", "-q", "--force-reinstall", "--no-deps", str(wheel)]]
    else:  # the tested set first (hash-checked), then the wheel on top of it
        new_venv(venv)
        steps = [[pip, "install", "-q", "-r", str(LOCK)], [pip, "install", "-q", "--no-deps", str(wheel)]]
    for cmd in steps + [[pip, "check"]]:
        out = run(cmd, cwd=root, env=user_env(root), timeout=2400)
        if out.returncode:
            sys.exit(f"wheel-smoke: {' '.join(cmd[1:3])} failed:\n{out.stdout[-2000:]}{out.stderr[-4000:]}")
    return venv


def check_layout(venv: Path, work: Path, env: dict[str, str]) -> None:
    code = ("import json, importlib.util as u; from tapas_mcp import _data; print(json.dumps({"
            "'resources': str(_data.resources()), 'skills': str(_data.skills()), 'checkout': str(_data.checkout_root()), "
            "'harness': bool(u.find_spec('tapas_bench')), 'tests': bool(u.find_spec('tests'))}))")
    out = run([str(venv / "bin" / "python"), "-c", code], cwd=work, env=env, timeout=120)
    info = json.loads(out.stdout or "{}")
    inside = str(venv.resolve())
    check(info.get("resources", "").startswith(inside) and info.get("skills", "").startswith(inside),
          "the installed package reads its data from inside the venv", json.dumps(info))
    check(info.get("checkout") == "None" and not info.get("harness") and not info.get("tests"),
          "no checkout, harness or tests reachable from the installed package", json.dumps(info))


def check_cli(venv: Path, work: Path, env: dict[str, str]) -> None:
    exe = str(venv / "bin" / "tapas-mcp")
    check_demo(CHECKS, venv, work, env)
    out = run([exe, "bench", "adapt", "--check-data"], cwd=work, env=env, timeout=900)
    check(out.returncode == 0, "tapas-mcp bench adapt --check-data", out.stdout[-1500:] + out.stderr[-1500:])
    llmp = REPO.parent / "shared" / "benchmarks" / "llmp"  # CI copies it beside the clone; not in the wheel
    if llmp.is_dir():
        benv, gt, runs = {**env, "TAPAS_LLMP_DATA": str(llmp)}, work / "gt.json", work / "llmp-smoke"
        sel = ["--domains", "blocksworld", "--problems", "1"]
        ok = run([exe, "bench", "llmp", *sel, "--write-gt-script", str(gt)], cwd=work, env=benv, timeout=600)
        out = run([exe, "bench", "llmp", *sel, "--scripted", str(gt), "--out", str(runs)], cwd=work, env=benv,
                  timeout=900) if ok.returncode == 0 else ok
        check(out.returncode == 0, "tapas-mcp bench llmp (scripted replies: mechanics only)", out.stderr[-1500:])
        out = run([exe, "bench", "report", "--in", str(runs), "--out", str(work / "report")], cwd=work, env=env,
                  timeout=300)
        check(out.returncode == 0 and "(paper)" in out.stdout, "tapas-mcp bench report (paper columns from the wheel)",
              out.stdout[-800:] + out.stderr[-800:])
    else:
        print(f"wheel-smoke: skipped bench llmp/report: no LLM+P data at {llmp}", flush=True)
    out = run([exe, "index"], cwd=work, env=env, timeout=600)
    check(out.returncode == 0, "tapas-mcp index", out.stderr[-1500:])
    out = run([exe, "bench", "system", "--help"], cwd=work, env=env, timeout=120)
    check(out.returncode == 2 and "test harness (tapas_bench) is not installed" in out.stderr,
          "tapas-mcp bench system names the missing harness", out.stderr[-1500:])


def _fake_provider():
    sys.path.insert(0, str(REPO))
    from tests.fixtures.up_code import BLOCKSWORLD_DOMAIN
    from tests.llm import llm_fakes as fk

    def reply(rec):
        msgs = (rec.body or {}).get("messages") or []
        system = msgs[0].get("content") or "" if msgs and msgs[0].get("role") == "system" else ""
        if "**Critic**" in system:
            return fk.openai_text('{"score": 0.9, "feedback": "complete and coherent"}')
        return fk.openai_text("Here is the domain.\n```python\n" + BLOCKSWORLD_DOMAIN + "\n```\n")

    fake = fk.FakeServer()
    fake.queue(*[reply] * 40)
    return fake, fk.SECRET


async def _mcp_session(venv: Path, work: Path, env: dict[str, str]) -> None:
    from mcp import Client, StdioServerParameters

    fake, key = _fake_provider()
    env = {**env, "TAPAS_LLM_PROVIDER": "openai", "TAPAS_LLM_BASE_URL": fake.url + "/v1", "TAPAS_LLM_MODEL": "m1",
           "TAPAS_LLM_API_KEY": key, "TAPAS_LLM_MAX_RETRIES": "0"}
    params = StdioServerParameters(command=str(venv / "bin" / "tapas-mcp"), args=["serve"], env=env, cwd=str(work))
    try:
        async with Client(params, read_timeout_seconds=600) as client:
            await check_memory(CHECKS, client)
            res = await client.call_tool("reset_world", {"world": "kitchen"})
            check(not res.is_error, "kitchen: reset_world", json.dumps(data(res))[:800])
            for skill, args in (("walk_to", {"target": "fridge"}), ("open", {"container": "fridge"})):
                res = await client.call_tool("execute_skill", {"world": "kitchen", "skill": skill, "args": args})
                check(not res.is_error and data(res).get("success") is True, f"kitchen: execute_skill {skill}",
                      json.dumps(data(res))[:800])
            check("(is_open fridge)" in (data(res).get("facts") or []), "kitchen: the fridge is open",
                  json.dumps(data(res))[:800])
            res = await client.call_tool("list_skills", {"world": "tabletop"})
            check(not res.is_error and len(data(res).get("skills") or []) >= 4, "tabletop: list_skills")
            example = await client.read_resource("tapas://examples/domain.py")
            check("Problem(" in "".join(getattr(c, "text", "") for c in example.contents), "resource tapas://examples/domain.py")
            res = await client.call_tool("generate_domain", {
                "description": "Blocks on a table and a robot hand that picks up, puts down, stacks and unstacks."})
            d = data(res)
            check(not res.is_error and d.get("accepted") is True and len(fake.requests) >= 2,
                  "LLM mode: generate_domain from a description (fake provider, prompts from the wheel)",
                  json.dumps(d)[:1500])
            system = ((fake.requests[0].body or {}).get("messages") or [{}])[0].get("content", "") if fake.requests else ""
            check("Domain Generator" in system, "LLM mode: the agent's system prompt came from the wheel", system[:300])
    finally:
        fake.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", default=None, help=KEEP_HELP)
    ap.add_argument("--reuse-venv", default=None, metavar="DIR",
                    help="development only: reinstall the wheel into this venv instead of a fresh one")
    args = ap.parse_args(argv)
    root = work_root(args.keep, "tapas-wheel-smoke-", CHECKS)
    # mkdtemp makes it 0700 and it stays so: sandboxed jobs run as nobody, who cannot enter it, so this
    # also checks that they need nothing from the install location after the uid change
    t0 = time.perf_counter()
    try:
        venv = build_and_install(root, Path(args.reuse_venv).resolve() if args.reuse_venv else None)
        work = root / "elsewhere"
        work.mkdir(exist_ok=True)
        env = user_env(root / "home")
        check_layout(venv, work, env)
        check_cli(venv, work, env)
        import anyio

        anyio.run(_mcp_session, venv, work, env)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(f"wheel-smoke: {'FAILED: ' + ', '.join(FAILURES) if FAILURES else 'all checks passed'} "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 1 if FAILURES else 0


if __name__ == "__main__":
    raise SystemExit(main())
