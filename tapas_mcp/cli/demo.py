"""``tapas-mcp demo``: a scripted MCP session against the real server over stdio.

It starts ``python -m tapas_mcp serve`` as a subprocess with a real MCP client, submits the colour +
size blocksworld of the TAPAS paper's Figure 1 in client-authored mode (no LLM, no API key, no
network), solves it (sizes are bounded integers: Fast Downward on the bounded-integer compilation, or a numeric planner), validates the plan and prints each step
with timings. The UP code it sends lives in ``resources/demo/colour_tower/``.

Then it executes the plan in the pybullet tabletop world (``execute_plan``: a Franka Panda and three
blocks named, coloured and sized like the model's objects, green on blue as in the model's initial
state), prints every executed step and the validator's verdict, and saves the storyboard PNG.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import anyio

from tapas_mcp import _data
from tapas_mcp.config import llm_configured

__all__ = ["run_demo", "DEMO_DIR", "DEMO_BLOCKS"]

DEMO_DIR = _data.resources("demo", "colour_tower")


def _structured(result) -> dict:
    data = getattr(result, "structured_content", None)
    if data is None:
        text = "".join(getattr(c, "text", "") for c in result.content)
        data = json.loads(text) if text.startswith("{") else {"text": text}
    return data


class DemoFailed(RuntimeError):
    pass


DOMAIN_NL = ("Blocks on a table and a robot hand. The hand can pick up a clear block from the table, put a held "
             "block down on the table, stack a held block on a clear block, and unstack a clear block from the "
             "block under it. The hand holds at most one block.")
INIT_NL = ("Three blocks: a large blue block (size 3), a red block (size 2) and a small green block (size 1). "
           "The green block is on the blue block; the blue and the red block are on the table. The hand is empty.")
GOAL_NL = ("Build a tower with the largest block at the bottom, the red block in the middle and the green block on "
           "top. A block may only be stacked on a larger block.")


#: the tabletop world for the demo model: names, colours and sizes (blue 6 cm > red 5 cm > green 4 cm)
#: match the model's objects and its size fluent; green starts on blue, as in the initial state.
DEMO_BLOCKS = [
    {"name": "blue_block", "color": "blue", "size": 0.06, "x": 0.5, "y": 0.0},
    {"name": "green_block", "color": "green", "size": 0.04, "on": "blue_block"},
    {"name": "red_block", "color": "red", "size": 0.05, "x": 0.5, "y": -0.18},
]
#: LLM mode: the model's object names are the LLM's; blocks named by colour ("blue_block", "large blue
#: block" ... map onto them: the executor and the re-planner match names by words and by type)
LLM_BLOCKS = [{**b, "name": b["name"].removesuffix("_block"), **({"on": "blue"} if "on" in b else {})}
              for b in DEMO_BLOCKS]


def _call_text(call: dict) -> str:
    args = ", ".join(f"{k}={v}" for k, v in (call.get("args") or {}).items())
    outcome = "ok" if call.get("success") else f"FAILED {call.get('error')}"
    return f"{call.get('skill')}({args}) -> {outcome}"


async def _execute(client, workspace: str, say, timings: dict, blocks: list[dict] | None = None) -> dict:
    """execute_plan in the tabletop world; prints the step log, re-plannings and the verdict."""
    say("\nExecuting the plan in the tabletop world (pybullet, headless; Franka Panda, blocks as in the model):")
    t = time.perf_counter()
    res = await client.call_tool("execute_plan", {"workspace": workspace, "world": "tabletop", "scenario": "custom",
                                                  "blocks": blocks or DEMO_BLOCKS, "image": False})
    timings["execute_plan"] = time.perf_counter() - t
    data = _structured(res)
    if res.is_error:
        raise DemoFailed(f"execute_plan failed: {json.dumps(data, indent=1)[:2000]}")
    for step in data.get("steps", []):
        plan = f" (re-plan {step['plan']})" if step.get("plan") else ""
        calls = "; ".join(_call_text(c) for c in step.get("calls", []))
        say(f"    {step['index'] + 1}. {step['step']}{plan}: {step['status']} [{calls}]")
    for rp in data.get("replans", []):
        say(f"    re-planning {rp['number']} after {rp.get('after_step')}: {rp['status']} -> "
            f"{', '.join(rp.get('steps') or []) or rp.get('detail')}")
    verdict = data.get("verdict") or {}
    goal = data.get("goal") or {}
    m = data.get("metrics") or {}
    say(f"[{timings['execute_plan']:5.2f} s] execute_plan: status={data['status']}; validator verdict: "
        f"{verdict.get('verdict')} ({verdict.get('source')}): {verdict.get('feedback', '')[:300]}")
    say(f"    goal atoms checked from geometry: {', '.join(a.get('goal', '') for a in goal.get('atoms', []))}; "
        f"missing: {', '.join(goal.get('missing', [])) or 'none'}")
    say(f"    {m.get('skills_run')} skills ({m.get('skills_failed')} failed), {m.get('sim_steps')} sim steps, "
        f"{m.get('sim_steps_per_s')} sim steps/s inside the skills")
    return data


def _keep_storyboard(data: dict, home: str, target: str | None, temporary: bool) -> str | None:
    """The storyboard's final path: in the demo home, or copied out when the home is a temporary
    directory that is removed at the end.

    The copy never follows a symbolic link: with no ``target`` it goes to a new file that
    :func:`tempfile.mkstemp` creates (``<tmp>/tapas-demo-storyboard-XXXX.png``: a fixed name in a shared
    temp directory could be a link planted by another user); an explicit ``target`` that is a link is
    refused (:class:`DemoFailed`) and is otherwise written through a fresh file renamed into place.
    """
    src = data.get("storyboard_path")
    if not src or not Path(src).is_file():
        return None
    if target is None and not temporary:
        return src
    png = Path(src).read_bytes()
    if target is None:
        fd, dest = tempfile.mkstemp(prefix="tapas-demo-storyboard-", suffix=".png")
        with os.fdopen(fd, "wb") as f:
            f.write(png)
        return dest
    dest_path = Path(target)
    if dest_path.is_symlink():
        raise DemoFailed(f"--storyboard {target} is a symbolic link: not written through it "
                         "(give the path of a regular file or of a new one)")
    dest_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tapas-storyboard-", suffix=".png", dir=dest_path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(png)
        os.replace(tmp, dest_path)  # replaces a name, never writes through a link planted meanwhile
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return str(dest_path)


async def _llm_session(client, say) -> dict:
    """LLM mode: the server's agents formulate the model from natural language (plan_task)."""
    say("LLM mode (TAPAS_LLM_PROVIDER is set): the server's agents write the model from natural language.\n")
    t = time.perf_counter()
    args = {"domain_description": DOMAIN_NL, "initial_state_description": INIT_NL, "goal_description": GOAL_NL}
    res = await client.call_tool("plan_task", args)
    data = _structured(res)
    if res.is_error:
        raise DemoFailed(f"plan_task failed: {json.dumps(data, indent=1)[:2000]}")
    say(f"[{time.perf_counter() - t:5.2f} s] plan_task: {json.dumps(data, indent=1)[:4000]}")
    return data


async def _session(home: str, out, storyboard: str | None = None, temporary: bool = False) -> dict:
    from mcp import Client, StdioServerParameters  # lazy: the mcp SDK (~400 ms); bench reads this module's data

    def say(msg: str = "") -> None:
        print(msg, file=out, flush=True)

    env = {k: v for k, v in os.environ.items() if k.startswith("TAPAS_LLM_")}
    env["TAPAS_HOME"] = home
    params = StdioServerParameters(command=sys.executable, args=["-m", "tapas_mcp", "serve"], env=env)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    async with Client(params, read_timeout_seconds=300) as client:
        timings["connect"] = time.perf_counter() - t0
        tools = await client.list_tools()
        say(f"connected to tapas-mcp over stdio in {timings['connect']:.2f} s; "
            f"{len(tools.tools)} tools: {', '.join(t.name for t in tools.tools)}")
        say("\nTask (TAPAS Figure 1): largest block at the bottom, red in the middle, green on top;"
            " a block may only be stacked on a larger block.\n")

        if llm_configured():
            data = await _llm_session(client, say)
            out_data = {"workspace": data.get("workspace"), "timings": timings, "result": data}
            if data.get("status") == "solved" and data.get("workspace"):
                execution = await _execute(client, data["workspace"], say, timings, blocks=LLM_BLOCKS)
                sb = _keep_storyboard(execution, home, storyboard, temporary)
                say(f"storyboard PNG: {sb}" if sb else "storyboard: not saved")
                out_data.update(execution=execution, storyboard=sb)
            return out_data

        workspace = None
        for stage, tool in (("domain", "generate_domain"), ("initial_state", "generate_initial_state"),
                            ("goal", "generate_goal")):
            code = (DEMO_DIR / f"{stage}.py").read_text(encoding="utf-8")
            args = {"code": code, "reason": f"demo: {stage} of the colour/size tower"}
            if workspace:
                args["workspace"] = workspace
            t = time.perf_counter()
            res = await client.call_tool(tool, args)
            timings[tool] = time.perf_counter() - t
            data = _structured(res)
            if res.is_error or not data.get("accepted"):
                raise DemoFailed(f"{tool} failed: {json.dumps(data, indent=1)[:2000]}")
            workspace = data["workspace"]
            summ = data.get("summary") or {}
            say(f"[{timings[tool]:5.2f} s] {tool:24s} accepted as version {data['version']}: "
                f"{len(summ.get('fluents', []))} fluents, {len(summ.get('actions', []))} actions, "
                f"{len(summ.get('objects', []))} objects, {len(summ.get('goals', []))} goals")

        t = time.perf_counter()
        res = await client.call_tool("solve", {"workspace": workspace})
        timings["solve"] = time.perf_counter() - t
        data = _structured(res)
        if res.is_error:
            raise DemoFailed(f"solve failed: {json.dumps(data, indent=1)[:2000]}")
        result = data["result"]
        say(f"[{timings['solve']:5.2f} s] solve: status={result['status']} planner={result.get('planner')} "
            f"({result.get('planner_reason')})")
        if result["status"] != "solved":
            raise DemoFailed(f"the demo problem was not solved: {result.get('message')}")
        for step in result["plan"]:
            say(f"    {step['index'] + 1}. {step['action']}({', '.join(step['args'])})")
        validation = result.get("validation") or {}
        say(f"plan length {result['length']}, cost {result.get('cost')}, planner time "
            f"{(result.get('planner_time_s') or 0):.2f} s; validated by {validation.get('validator')}: "
            f"{'VALID' if validation.get('valid') else 'INVALID ' + str(validation.get('reason'))}")
        if not validation.get("valid"):
            raise DemoFailed("the plan did not validate")

        hist = await client.read_resource(f"tapas://workspaces/{workspace}/plan")
        say(f"\nresource tapas://workspaces/{workspace}/plan:\n"
            + "".join(getattr(c, "text", "") for c in hist.contents))

        execution = await _execute(client, workspace, say, timings)
        sb = _keep_storyboard(execution, home, storyboard, temporary)
        if sb:
            say(f"storyboard PNG ({execution.get('metrics', {}).get('frames')} frames): {sb}"
                + (f"  (also resource {execution.get('storyboard_uri')})" if not temporary else ""))
        else:
            say("storyboard: not saved (" + "; ".join(execution.get("warnings", [])[:3]) + ")")
        if execution["status"] != "success":
            raise DemoFailed(f"the plan did not reach the goal in the world: {execution.get('message')}")
    total = time.perf_counter() - t0
    say(f"summary: workspace {workspace}, {len(result['plan'])} steps, valid plan, executed in the tabletop world "
        f"({execution['status']}), total {total:.2f} s" + ("" if temporary else f" (data in {home})"))
    return {"workspace": workspace, "timings": timings, "result": result, "execution": execution,
            "storyboard": sb}


def run_demo(home: str | None = None, out=None, storyboard: str | None = None) -> int:
    """Run the demo; ``home``: data directory (default: a temporary one, removed at the end; the
    storyboard is then copied to ``storyboard`` or a new ``<tmp>/tapas-demo-storyboard-*.png``)."""
    out = out or sys.stdout
    tmp = None
    if home is None:
        tmp = tempfile.TemporaryDirectory(prefix="tapas-demo-")
        home = tmp.name
    try:
        anyio.run(_session, home, out, storyboard, tmp is not None)
        return 0
    except DemoFailed as exc:
        print(f"demo failed: {exc}", file=sys.stderr)
        return 1
    finally:
        if tmp is not None:
            tmp.cleanup()
