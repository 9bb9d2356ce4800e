"""CI step 2: the newest versions that pyproject.toml allows, not the lock.

A fresh venv gets ``pip install --upgrade '<checkout>[test,postgres]'`` (the project built as a wheel; every
dependency resolved to the newest release inside its range today). Then:

* the packages whose version differs from ``requirements.lock`` (name, locked -> newest), and the ones
  the lock does not have;
* a short smoke from an unrelated folder against the installed ``tapas-mcp``: over MCP stdio
  ``store_memory`` / ``recall_memory`` (offline embeddings: onnxruntime, tokenizers, chromadb) and
  ``solve`` (a PDDL pair: Unified Planning, Fast Downward); the debugger's retriever on the labelled
  failure cases (hit rate in the top 3 at least 0.8, as tests/rag); ``tapas-mcp demo``; when
  ``TAPAS_TEST_PG_URL`` is set (``.ci/run`` starts PostgreSQL), the workspace store on it (psycopg).

A failure names the packages that moved since the lock, those named in a failure's message first
(an ``internal_error`` names its dependency, docs/DEPENDENCIES.md says what to do). Run by
``.ci/run`` with the checkout's venv (the MCP client side stays at the locked versions):
``python .ci/newest_smoke.py [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _smoke import KEEP_HELP, REPO, Checks, check_demo, check_memory, data, new_venv, user_env, work_root  # noqa: E402
from lockfile import canonical, locked_versions  # noqa: E402

CHECKS = Checks("newest-versions")
#: the project itself and the venv's own tools: not dependencies
NOT_DEPENDENCIES = {"tapas-mcp", "pip", "setuptools", "wheel"}
MIN_HIT_RATE = 0.8


def install_newest(venv: Path, root: Path) -> None:
    new_venv(venv)
    out = CHECKS.run([str(venv / "bin" / "pip"), "install", "-q", "--upgrade", f"{REPO}[test,postgres]"], cwd=root,
                     env=user_env(root / "home"), timeout=2400)
    if out.returncode:
        CHECKS.say("installing the newest allowed versions failed (the ranges in pyproject.toml cannot be met "
                   f"today, or a release does not install):\n{out.stdout[-2000:]}{out.stderr[-4000:]}")
        sys.exit(1)


def installed_versions(venv: Path) -> dict[str, str]:
    code = ("import json, importlib.metadata as m; "
            "print(json.dumps({d.metadata['Name']: d.version for d in m.distributions()}))")
    out = CHECKS.run([str(venv / "bin" / "python"), "-c", code], cwd=venv, env=user_env(venv), timeout=120)
    return {canonical(k): v for k, v in json.loads(out.stdout).items()}


def moved_packages(locked: dict[str, str], installed: dict[str, str]) -> list[tuple[str, str | None, str | None]]:
    """(name, locked version or None, installed version or None) for every package that differs."""
    names = (set(locked) | set(installed)) - NOT_DEPENDENCIES
    return sorted((n, locked.get(n), installed.get(n)) for n in names if locked.get(n) != installed.get(n))


def describe(moved: tuple[str, str | None, str | None]) -> str:
    name, old, new = moved
    return f"{name}: {old or '(not in the lock)'} -> {new or '(not installed)'}"


def check_rag(venv: Path, work: Path, env: dict[str, str]) -> None:
    cases = json.loads((REPO / "tests" / "rag" / "failure_cases.json").read_text(encoding="utf-8"))["cases"]
    code = ("import json, sys; from tapas_mcp.config import load_settings; "
            "from tapas_mcp.rag.index import build_index; r = build_index(settings=load_settings()); "
            "qs = json.load(sys.stdin); print(json.dumps([[h.id for h in r.search(q, k=3)] for q in qs]))")
    out = CHECKS.run([str(venv / "bin" / "python"), "-c", code], cwd=work, env=env, timeout=900,
                     input=json.dumps([c["error"] for c in cases]))
    try:
        ranked = json.loads(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        CHECKS.check(False, "the debugger's retriever answers", out.stderr[-1500:])
        return
    hits = sum(c["expected"] in ids for c, ids in zip(cases, ranked))
    CHECKS.check(out.returncode == 0 and hits >= MIN_HIT_RATE * len(cases),
                 f"the debugger's retriever: {hits}/{len(cases)} failure cases answered in the top 3",
                 out.stderr[-1500:])


async def check_mcp(venv: Path, work: Path, env: dict[str, str]) -> None:
    from mcp import Client, StdioServerParameters

    demo = REPO / "resources" / "demo" / "kitchen_task"
    params = StdioServerParameters(command=str(venv / "bin" / "tapas-mcp"), args=["serve"], env=env, cwd=str(work))
    async with Client(params, read_timeout_seconds=600) as client:
        await check_memory(CHECKS, client)
        res = await client.call_tool("solve", {"domain_pddl": (demo / "domain.pddl").read_text(encoding="utf-8"),
                                               "problem_pddl": (demo / "problem.pddl").read_text(encoding="utf-8")})
        result = data(res).get("result") or {}
        CHECKS.check(not res.is_error and result.get("status") == "solved" and bool(result.get("plan"))
                     and (result.get("validation") or {}).get("valid") is True,
                     "solve (a PDDL pair; plan found and validated)", json.dumps(data(res))[:1500])


def check_postgres(venv: Path, work: Path, env: dict[str, str]) -> None:
    """The store on PostgreSQL with the newest psycopg: migrate a fresh schema, commit twice, read back."""
    url = os.environ.get("TAPAS_TEST_PG_URL")
    if not url:
        CHECKS.say("TAPAS_TEST_PG_URL unset: the PostgreSQL store is not smoked here")
        return
    code = ("import os, secrets, psycopg; from tapas_mcp.workspaces import WorkspaceStore; url = os.environ['SMOKE_PG_URL']; "
            "schema = 'smoke_' + secrets.token_hex(4); c = psycopg.connect(url, autocommit=True); "
            "c.execute('CREATE SCHEMA ' + schema)\n"
            "try:\n"
            " s = WorkspaceStore(url + ('&' if '?' in url else '?') + 'options=-csearch_path%3D' + schema)\n"
            " ws = s.create().id; s.commit(ws, 'domain', 'a'); v = s.commit(ws, 'domain', 'b', base_version=1)\n"
            " print(v.version, s.artifact(ws, 'domain').text, s.backend); s.close()\n"
            "finally:\n"
            " c.execute('DROP SCHEMA ' + schema + ' CASCADE')")
    out = CHECKS.run([str(venv / "bin" / "python"), "-c", code], cwd=work, env={**env, "SMOKE_PG_URL": url},
                     timeout=300)  # the URL (a password) not on the logged command line
    CHECKS.check(out.returncode == 0 and out.stdout.split() == ["2", "b", "postgresql"],
                 "the workspace store on PostgreSQL (psycopg)", (out.stdout + out.stderr)[-1500:])


def suspects(moved: list[tuple[str, str | None, str | None]]) -> list[str]:
    """The moved packages that a failure's text names (as distribution or import name)."""
    text = " ".join(CHECKS.details.values()).lower()
    named = []
    for name, _, _ in moved:
        forms = {name, name.replace("-", "_"), name.replace("-", ".")}
        if any(re.search(rf"(?<![\w.-]){re.escape(f)}(?![\w-])", text) for f in forms):
            named.append(name)
    return named


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", default=None, help=KEEP_HELP)
    args = ap.parse_args(argv)
    root = work_root(args.keep, "tapas-newest-", CHECKS)
    t0 = time.perf_counter()
    try:
        venv = root / "venv"
        install_newest(venv, root)
        t_install = time.perf_counter() - t0
        moved = moved_packages(locked_versions(), installed_versions(venv))
        if moved:
            CHECKS.say(f"{len(moved)} package(s) differ from requirements.lock (locked -> newest allowed):")
            for m in moved:
                CHECKS.say("  " + describe(m))
        else:
            CHECKS.say("the newest allowed versions are the locked ones")
        work = root / "elsewhere"
        work.mkdir(exist_ok=True)
        env = user_env(root / "home")
        import anyio

        try:
            anyio.run(check_mcp, venv, work, env)
        except Exception as exc:  # the server did not start or the session broke: still a named failure
            CHECKS.check(False, "the MCP session over stdio", f"{type(exc).__name__}: {exc}"[:1500])
        check_rag(venv, work, env)
        check_demo(CHECKS, venv, work, env)
        check_postgres(venv, work, env)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    total = time.perf_counter() - t0
    if not CHECKS.failures:
        CHECKS.say(f"all checks passed ({total:.0f} s, of which installing {t_install:.0f} s)")
        return 0
    CHECKS.say(f"FAILED: {', '.join(CHECKS.failures)} ({total:.0f} s)")
    if not moved:
        CHECKS.say("no package differs from requirements.lock: not a new release; step 1 should fail the same way")
    else:
        named = suspects(moved)
        if named:
            CHECKS.say("named in the failures: " + "; ".join(describe(m) for m in moved if m[0] in named))
        others = [describe(m) for m in moved if m[0] not in named]
        if others:
            CHECKS.say(("also moved" if named else "moved since the lock (the suspects)") + ": " + "; ".join(others))
        CHECKS.say("what to do: docs/DEPENDENCIES.md, 'When the newest-versions step fails'")
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
