"""World process: ``python -m tapas_mcp.world.worker <world>`` answers JSON-line requests on stdin.

pybullet writes to fd 1 from C, so before anything imports it the real stdout is duplicated for the
protocol and fd 1 is pointed at stderr. One request per line, one response per line::

    {"id": 1, "op": "reset", "scenario": "sizes", "seed": 0}
    {"id": 1, "ok": true, "result": {...}}            or  {"id": 1, "ok": false, "error": {...}}

Ops: ping, reset, skill, state, facts, render, skills, disturb (and, with --debug-ops, _crash/_hang).
"""

from __future__ import annotations

import base64
import importlib
import json
import os
import resource
import sys
import tempfile
import time
import traceback

from tapas_mcp.world.skills import SkillFailure

__all__ = ["main", "WORLD_CLASSES"]

WORLD_CLASSES = {
    "tabletop": ("tapas_mcp.world.tabletop", "TabletopWorld"),
    "kitchen": ("tapas_mcp.world.kitchen", "KitchenWorld"),
}


def _protocol_stream():
    proto_fd = os.dup(1)
    os.dup2(2, 1)  # anything written to fd 1 from now on (C code included) lands on stderr
    sys.stdout = sys.stderr
    return os.fdopen(proto_fd, "w", buffering=1, encoding="utf-8")


def _import_world(mod_name: str):
    """Import a world module without pybullet's ``pybullet build time: ...`` line (C, fd 2, on import).

    Everything else written to fd 2 meanwhile is passed on.
    """
    with tempfile.TemporaryFile() as captured:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            return importlib.import_module(mod_name)
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            rest = [line for line in captured.read().decode("utf-8", "replace").splitlines(keepends=True)
                    if not line.startswith("pybullet build time:")]
            sys.stderr.write("".join(rest))


def main(argv: list[str] | None = None) -> int:
    out = _protocol_stream()
    argv = sys.argv[1:] if argv is None else argv
    name = argv[0] if argv else "tabletop"
    gui = "--gui" in argv
    debug_ops = "--debug-ops" in argv  # the manager's debug_ops (tests), never a user setting

    mod_name, cls_name = WORLD_CLASSES[name]
    cls = getattr(_import_world(mod_name), cls_name)
    world = cls(gui=gui)
    world.reset(None, 0)

    def answer(rid, ok: bool, payload) -> None:
        msg = {"id": rid, "ok": ok, ("result" if ok else "error"): payload}
        out.write(json.dumps(msg) + "\n")
        out.flush()

    def png(flag) -> str | None:
        return base64.b64encode(world.render_png()).decode("ascii") if flag else None

    answer(0, True, {"ready": name, "pid": os.getpid()})
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        rid = None
        try:
            req = json.loads(line)
            rid, op = req.get("id"), req.get("op")
            t0 = time.perf_counter()
            if op == "ping":
                res = {"pong": True, "steps": world.steps}
            elif op == "reset":
                res = {"state": world.reset(req.get("scenario"), int(req.get("seed", 0)), req.get("options")).model_dump(mode="json"),
                       "png": png(req.get("image"))}
            elif op == "skill":
                r = world.execute(req["skill"], req.get("args"))
                res = {"result": r.model_dump(mode="json"), "png": png(req.get("image"))}
            elif op == "state":
                res = {"state": world.state().model_dump(mode="json"), "png": png(req.get("image"))}
            elif op == "disturb":
                res = {"state": world.disturb(str(req.get("object")), list(req.get("velocity") or []),
                                              int(req.get("steps", 240))).model_dump(mode="json")}
            elif op == "facts":
                res = {"facts": world.facts()}
            elif op == "render":
                res = {"png": base64.b64encode(world.render_png(int(req.get("width", 320)), int(req.get("height", 240)),
                                                                str(req.get("view", "default")))).decode("ascii")}
            elif op == "skills":
                res = {"skills": [s.model_dump(mode="json") for s in world.definitions.values()],
                       "scenarios": list(world.scenarios)}
            elif op == "_crash" and debug_ops:  # simulate a physics crash (SIGABRT), without a core file

                resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
                os.abort()
            elif op == "_hang" and debug_ops:
                while True:
                    time.sleep(1)
            elif op == "quit":
                answer(rid, True, {"bye": True})
                break
            else:
                raise SkillFailure("bad_args", f"unknown op {op!r}")
            res["wall_s"] = round(time.perf_counter() - t0, 4)
            answer(rid, True, res)
        except SkillFailure as exc:
            answer(rid, False, {"code": exc.code, "message": exc.message, "hint": exc.hint})
        except Exception as exc:  # report, keep serving
            traceback.print_exc(file=sys.stderr)
            answer(rid, False, {"code": "world_error", "message": f"{type(exc).__name__}: {exc}"})
    world.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
