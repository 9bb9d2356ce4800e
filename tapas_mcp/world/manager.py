"""WorldManager: the server-side handle on skill worlds, each running in its own process.

The server process never imports pybullet. Each world (``tabletop``, ``kitchen``) is a child
process (``python -m tapas_mcp.world.worker``) spoken to with JSON lines over pipes. A request has a
timeout; a child that crashes or hangs is killed and the call answers a structured error
(``world_crashed`` / ``world_timeout``); the next call starts a fresh child and re-applies the last
``reset`` (scenario, seed), so the server keeps working.
"""

from __future__ import annotations

import base64
import itertools
import json
import logging
import os
import queue
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from typing import Any

from tapas_mcp import _data
from tapas_mcp.errors import InvalidInput, TapasError
from tapas_mcp.world.models import SkillInfo, SkillResult, WorldState

__all__ = ["WORLDS", "WorldError", "WorldManager"]

log = logging.getLogger(__name__)

WORLDS = ("tabletop", "kitchen")
_PKG_ROOT = _data.import_root()


class WorldError(TapasError):
    """A world could not answer (crash, timeout, bad scenario, ...)."""

    code = "world_error"


@dataclass
class _Child:
    proc: subprocess.Popen
    lines: "queue.Queue[str | None]" = field(default_factory=queue.Queue)

    def alive(self) -> bool:
        return self.proc.poll() is None


class WorldManager:
    """Owns one child process per world; thread-safe (one request per world at a time)."""

    def __init__(self, *, timeout_s: float = 120.0, start_timeout_s: float = 60.0, gui: bool = False,
                 debug_ops: bool = False, quiet: bool = False) -> None:
        self.timeout_s = timeout_s
        self.start_timeout_s = start_timeout_s
        self.gui = gui
        self.debug_ops = debug_ops
        self.quiet = quiet
        self._children: dict[str, _Child] = {}
        self._locks = {w: threading.Lock() for w in WORLDS}
        self._last_reset: dict[str, dict[str, Any]] = {}
        self._restarted: dict[str, bool] = {}
        self._ids = itertools.count(1)

    # ------------------------------------------------------------------ process handling
    def _spawn(self, world: str) -> _Child:
        env = dict(os.environ)
        env["PYTHONPATH"] = str(_PKG_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env["PYTHONUNBUFFERED"] = "1"
        args = ([sys.executable, "-m", "tapas_mcp.world.worker", world] + (["--gui"] if self.gui else [])
                + (["--debug-ops"] if self.debug_ops else []))
        proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL if self.quiet else None, env=env, text=True,
                                encoding="utf-8", bufsize=1, close_fds=True)
        child = _Child(proc)

        def pump() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                child.lines.put(line)
            child.lines.put(None)

        threading.Thread(target=pump, name=f"world-{world}-reader", daemon=True).start()
        hello = self._read(child, self.start_timeout_s, world)
        log.info("world %s started (pid %s)", world, hello.get("pid"))
        return child

    def _kill(self, world: str) -> None:
        child = self._children.pop(world, None)
        if child is None:
            return
        try:
            child.proc.kill()
            child.proc.wait(timeout=5)
        except Exception:  # pragma: no cover
            log.debug("kill of world %s failed", world, exc_info=True)

    def _read(self, child: _Child, timeout: float, world: str) -> dict:
        try:
            line = child.lines.get(timeout=timeout)
        except queue.Empty:
            child.proc.kill()
            raise WorldError(f"world {world} did not answer within {timeout:.0f} s; it was stopped",
                             code="world_timeout", hint="the next call restarts it (state is reset)") from None
        if line is None:
            rc = child.proc.wait(timeout=5)
            raise WorldError(f"world {world} process ended unexpectedly (exit code {rc})", code="world_crashed",
                             hint="the next call restarts the world in its last scenario and seed; its state is lost")
        msg = json.loads(line)
        if not msg.get("ok"):
            err = msg.get("error") or {}
            raise WorldError(err.get("message", "world error"), code=err.get("code", "world_error"), hint=err.get("hint"))
        return msg["result"]

    def _child(self, world: str) -> _Child:
        child = self._children.get(world)
        if child is not None and child.alive():
            return child
        if child is not None:
            self._kill(world)
            self._restarted[world] = True
        child = self._spawn(world)
        self._children[world] = child
        last = self._last_reset.get(world)
        if last:
            self._send(world, child, {"op": "reset", **last}, self.timeout_s)
        return child

    def _send(self, world: str, child: _Child, req: dict, timeout: float) -> dict:
        req = {"id": next(self._ids), **req}
        try:
            assert child.proc.stdin is not None
            child.proc.stdin.write(json.dumps(req) + "\n")
            child.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass  # the reader reports the crash
        try:
            return self._read(child, timeout, world)
        except WorldError as exc:
            if exc.code in ("world_timeout", "world_crashed"):
                self._kill(world)
                self._restarted[world] = True
            raise

    def request(self, world: str, op: str, timeout_s: float | None = None, **fields: Any) -> dict:
        """Send one request to ``world`` (starting it if needed) and return its result payload."""
        if world not in WORLDS:
            raise InvalidInput(f"unknown world {world!r}", hint=f"worlds: {', '.join(WORLDS)}")
        try:  # free-form arguments come back in the result: a lone surrogate would make it unserialisable
            json.dumps(fields, ensure_ascii=False, allow_nan=False).encode("utf-8")
        except (UnicodeEncodeError, ValueError) as exc:
            raise InvalidInput(f"the {op} request contains text that is not valid Unicode or a non-finite number",
                               hint="send UTF-8 text without lone surrogates and finite numbers",
                               details={"problem": type(exc).__name__}) from None
        with self._locks[world]:
            child = self._child(world)
            return self._send(world, child, {"op": op, **fields}, timeout_s or self.timeout_s)

    def _take_restarted(self, world: str) -> bool:
        return self._restarted.pop(world, False)

    # ------------------------------------------------------------------ public API
    def reset(self, world: str, scenario: str | None = None, seed: int = 0, options: dict | None = None,
              image: bool = False) -> tuple[WorldState, bytes | None]:
        """Rebuild ``world`` in ``scenario`` with ``seed``. Returns the state (and a PNG if asked)."""
        req = {"scenario": scenario, "seed": int(seed), "options": options}
        res = self.request(world, "reset", image=image, **req)
        self._last_reset[world] = req
        state = WorldState.model_validate(res["state"])
        state.restarted = self._take_restarted(world)
        return state, _png(res)

    def execute(self, world: str, skill: str, args: dict | list | None = None,
                image: bool = False) -> tuple[SkillResult, bytes | None]:
        """Run one skill; failures of the skill are a SkillResult with success=false (not an exception)."""
        res = self.request(world, "skill", skill=skill, args=args, image=image)
        result = SkillResult.model_validate(res["result"])
        if self._take_restarted(world):
            result.observation = "(the world was restarted after a crash: state reset) " + result.observation
        return result, _png(res)

    def state(self, world: str, image: bool = False) -> tuple[WorldState, bytes | None]:
        res = self.request(world, "state", image=image)
        state = WorldState.model_validate(res["state"])
        state.restarted = self._take_restarted(world)
        return state, _png(res)

    def disturb(self, world: str, obj: str, velocity: list[float], steps: int = 240) -> WorldState:
        """Push an object (a disturbance for tests and demos, e.g. knock a tower over), then let it settle."""
        res = self.request(world, "disturb", object=obj, velocity=list(velocity), steps=int(steps))
        return WorldState.model_validate(res["state"])

    def facts(self, world: str) -> list[str]:
        """The world's current facts (PDDL-like atoms computed from geometry)."""
        return list(self.request(world, "facts")["facts"])

    def render_png(self, world: str, width: int = 320, height: int = 240, view: str = "default") -> bytes:
        """A PNG from a camera (TinyRenderer). Views: default; tabletop 'top', 'front'; kitchen 'top',
        'agent' (first person)."""
        return base64.b64decode(self.request(world, "render", width=int(width), height=int(height), view=view)["png"])

    def list_skills(self, world: str) -> tuple[list[SkillInfo], list[str]]:
        """Skill definitions and scenario names of ``world``."""
        res = self.request(world, "skills")
        return [SkillInfo.model_validate(s) for s in res["skills"]], list(res["scenarios"])

    def close(self) -> None:
        for world in list(self._children):
            child = self._children.get(world)
            if child is not None and child.alive():
                try:
                    assert child.proc.stdin is not None
                    child.proc.stdin.write(json.dumps({"id": 0, "op": "quit"}) + "\n")
                    child.proc.stdin.flush()
                    child.proc.wait(timeout=3)
                except Exception:
                    pass
            self._kill(world)

    def __enter__(self) -> "WorldManager":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _png(res: dict) -> bytes | None:
    data = res.get("png")
    return base64.b64decode(data) if data else None
