"""Common machinery of a pybullet skill world: stepping, argument binding, facts, side effects, PNG.

Import this module only in a world process (it imports pybullet, which writes to fd 1 from C);
the server process talks to worlds through :class:`tapas_mcp.world.manager.WorldManager`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pybullet as p

from tapas_mcp.vocab import normalise
from tapas_mcp.world.models import ObjectState, SideEffect, SkillMetrics, SkillResult, WorldState
from tapas_mcp.world.png import encode_png  # pybullet-free; re-exported here
from tapas_mcp.world.skills import SkillFailure, implementations, load_definitions

__all__ = ["BaseWorld", "encode_png", "SkillFailure"]

DT = 1.0 / 240.0
MOVE_TOL_M = 0.005  # an object whose centre moved more than this during a skill "moved"
TURN_TOL_RAD = 0.05


def tilt_of(quat: tuple[float, ...] | list[float]) -> float:
    """Angle between the body's z axis and the world's z axis (cube symmetry: min over the 3 axes)."""
    m = p.getMatrixFromQuaternion(quat)
    # columns are the body axes; the best-aligned body axis with world z decides the tilt
    best = max(abs(m[6]), abs(m[7]), abs(m[8]))
    return math.acos(max(-1.0, min(1.0, best)))


class BaseWorld:
    """A pybullet world (DIRECT unless ``gui``) with skills from ``skills/<name>.json``."""

    name = "base"
    scenarios: tuple[str, ...] = ()

    def __init__(self, *, gui: bool = False) -> None:
        self.gui = gui
        self.cid = p.connect(p.GUI if gui else p.DIRECT)
        self.scenario = ""
        self.seed = 0
        self.steps = 0
        self.ik_calls = 0
        self.rng = np.random.default_rng(0)
        self.objects: dict[str, int] = {}  # movable objects reported in facts / side effects
        self.kinds: dict[str, str] = {}  # every named thing -> kind
        self.props: dict[str, dict[str, Any]] = {}
        self.definitions = load_definitions(self.name)
        self.impl = implementations(self.name)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, scenario: str | None = None, seed: int = 0, options: dict | None = None) -> WorldState:
        scenario = scenario or self.scenarios[0]
        if scenario not in self.scenarios:
            raise SkillFailure("bad_args", f"{self.name} has no scenario {scenario!r}",
                               hint=f"scenarios: {', '.join(self.scenarios)}")
        p.resetSimulation(physicsClientId=self.cid)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, fixedTimeStep=DT, physicsClientId=self.cid)
        p.setGravity(0, 0, -9.81, physicsClientId=self.cid)
        self.scenario, self.seed = scenario, int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.steps = 0
        self.objects, self.kinds, self.props = {}, {}, {}
        self.build(scenario, options or {})
        return self.state()

    def build(self, scenario: str, options: dict) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        try:
            p.disconnect(self.cid)
        except Exception:
            pass

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance the physics ``n`` steps (steps are counted; nothing here looks at the clock)."""
        for _ in range(n):
            self.before_step()
            p.stepSimulation(physicsClientId=self.cid)
            self.steps += 1
        self.after_steps(n)

    def before_step(self) -> None:
        """Per-step hook (e.g. keep a carried item at the hand)."""

    def after_steps(self, n: int) -> None:
        """Hook after a batch of ``n`` steps (e.g. heating)."""

    # ------------------------------------------------------------------ geometry helpers
    def pose(self, name: str) -> tuple[np.ndarray, tuple[float, ...]]:
        pos, orn = p.getBasePositionAndOrientation(self.objects[name], physicsClientId=self.cid)
        return np.array(pos), orn

    def aabb(self, body: int, link: int = -1) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = p.getAABB(body, link, physicsClientId=self.cid)
        return np.array(lo), np.array(hi)

    def snapshot(self) -> dict[str, tuple[np.ndarray, tuple[float, ...]]]:
        return {n: self.pose(n) for n in self.objects}

    # ------------------------------------------------------------------ to implement
    def facts(self) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def object_states(self) -> list[ObjectState]:
        out = []
        for n, b in self.objects.items():
            pos, orn = self.pose(n)
            lo, hi = self.aabb(b)
            pr = self.props.get(n, {})
            out.append(ObjectState(name=n, kind=self.kinds.get(n, "object"), position=[round(float(v), 4) for v in pos],
                                   yaw=round(float(p.getEulerFromQuaternion(orn)[2]), 4),
                                   tilt_rad=round(tilt_of(orn), 4), size=[round(float(v), 4) for v in (hi - lo)],
                                   color=pr.get("color"), extra={k: v for k, v in pr.items() if k != "color"}))
        return out

    def camera(self, view: str = "default") -> tuple[list[float], list[float], float, float]:
        """(eye, target, fov, far) of a camera view (worlds add views such as 'top' or 'agent')."""
        return [1.2, 0.0, 0.8], [0.4, 0.0, 0.1], 50.0, 5.0

    def state(self) -> WorldState:
        return WorldState(world=self.name, scenario=self.scenario, seed=self.seed, facts=self.facts(),
                          objects=self.object_states(), sim_steps=self.steps, sim_time_s=round(self.steps * DT, 4))

    def render_png(self, width: int = 320, height: int = 240, view: str = "default") -> bytes:
        """PNG of a camera view (TinyRenderer, CPU)."""
        width, height = max(16, min(int(width), 1280)), max(16, min(int(height), 960))
        eye, target, fov, far = self.camera(view)
        view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=self.cid)
        proj = p.computeProjectionMatrixFOV(fov, width / height, 0.05, far, physicsClientId=self.cid)
        _, _, px, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                                          physicsClientId=self.cid)
        rgba = np.asarray(px, dtype=np.uint8).reshape(height, width, 4)
        return encode_png(np.ascontiguousarray(rgba[:, :, :3]))

    def disturb(self, name: str, velocity: list[float], steps: int = 240) -> WorldState:
        """Test / demo hook, not a skill: give object ``name`` a linear velocity (m/s) and let the world run."""
        if name not in self.objects:
            raise SkillFailure("unknown_object", f"no object {name!r}", hint=", ".join(self.objects))
        if len(velocity) != 3 or not all(math.isfinite(float(v)) and abs(float(v)) <= 10 for v in velocity):
            raise SkillFailure("bad_args", "velocity must be 3 finite numbers within +-10 m/s")
        p.resetBaseVelocity(self.objects[name], [float(v) for v in velocity], [0, 0, 0], physicsClientId=self.cid)
        self.step(max(1, min(int(steps), 4800)))
        return self.state()

    # ------------------------------------------------------------------ skills
    def objects_of(self, typ: str) -> list[str]:
        """Names an argument of type ``typ`` may take (world specific)."""
        return sorted(n for n, k in self.kinds.items() if k == typ)

    def bind(self, skill: str, args: dict | list | None) -> dict[str, Any]:
        info = self.definitions[skill]
        params = info.parameters
        if args is None:
            args = {}
        if isinstance(args, (list, tuple)):
            if len(args) > len(params):
                raise SkillFailure("bad_args", f"{skill} takes {len(params)} argument(s), got {len(args)}",
                                   hint=self.signature(skill))
            args = {pp.name: v for pp, v in zip(params, args)}
        if not isinstance(args, dict):
            raise SkillFailure("bad_args", "args must be an object (name -> value) or a list", hint=self.signature(skill))
        known = {pp.name for pp in params}
        unknown = sorted(set(args) - known)
        if unknown:
            raise SkillFailure("bad_args", f"{skill} has no argument(s) {', '.join(unknown)}", hint=self.signature(skill))
        bound: dict[str, Any] = {}
        for pp in params:
            if pp.name not in args or args[pp.name] is None:
                if pp.optional:
                    bound[pp.name] = pp.default
                    continue
                raise SkillFailure("bad_args", f"{skill} needs the argument {pp.name!r} ({pp.type})",
                                   hint=self.signature(skill))
            value = args[pp.name]
            if pp.type == "number":
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise SkillFailure("bad_args", f"{pp.name} must be a number, got {value!r}") from None
                if not math.isfinite(value):
                    raise SkillFailure("bad_args", f"{pp.name} must be finite")
            else:
                if not isinstance(value, str):
                    raise SkillFailure("bad_args", f"{pp.name} must be an object name (string), got {value!r}")
                value = self.canonical(value)
                allowed = self.objects_of(pp.type)
                if value not in allowed:
                    raise SkillFailure("unknown_object", f"no {pp.type} named {value!r} in this world",
                                       hint=f"{pp.type} objects: {', '.join(allowed) or 'none'}")
            bound[pp.name] = value
        return bound

    #: other names of objects (e.g. VirtualHome's ``kitchentable``)
    aliases: dict[str, str] = {}

    def canonical(self, value: str) -> str:
        """Normalise an object name: case, separators and camelCase (:func:`tapas_mcp.vocab.normalise`,
        ``_`` between words: ``Kitchen-Table`` / ``kitchenTable`` -> ``kitchen_table``; a name known only
        joined, such as ``kitchentable``, is found too), aliases, VirtualHome-style ids (``fridge_305``)."""
        v = normalise(value, "_")
        for key in (v, normalise(value)):
            if key in self.kinds:
                return key
            if key in self.aliases:
                return self.aliases[key]
        base, _, suffix = v.rpartition("_")
        if base and suffix.isdigit():
            base = self.aliases.get(base, base)
            if base in self.kinds:
                return base
        return v

    def signature(self, skill: str) -> str:
        info = self.definitions[skill]
        return f"{skill}(" + ", ".join(f"{pp.name}: {pp.type}" for pp in info.parameters) + ")"

    def execute(self, skill: str, args: dict | list | None = None) -> SkillResult:
        """Run one skill: bind and check args, execute, report outcome, side effects, facts, metrics."""
        t0 = time.perf_counter()
        steps0, ik0 = self.steps, self.ik_calls
        facts0 = set(self.facts())
        before = self.snapshot()
        shown_args = args if isinstance(args, dict) else {"_positional": list(args or [])}
        moved_ok: set[str] = {getattr(self, "held", None)} - {None}  # a carried object moves with the hand
        error = hint = None
        if skill not in self.definitions or skill not in self.impl:
            success = False
            error, obs = "unknown_skill", f"{self.name} has no skill {skill!r}"
            hint = "skills: " + ", ".join(self.definitions)
        else:
            try:
                bound = self.bind(skill, args)
                shown_args = bound
                params = self.definitions[skill].parameters
                if params and params[0].type != "number":  # the skill's own object moving is the point
                    moved_ok.add(str(bound[params[0].name]))
                out = self.impl[skill](self, **bound)
                if isinstance(out, tuple):
                    obs, moved_ok = out[0], moved_ok | set(out[1])
                else:
                    obs = out
                success = True
            except SkillFailure as exc:
                success, error, obs, hint = False, exc.code, exc.message, exc.hint
        after = self.snapshot()
        side = []
        for n, (pos1, orn1) in after.items():
            if n in moved_ok or n not in before:
                continue
            pos0, orn0 = before[n]
            d = float(np.linalg.norm(pos1 - pos0))
            ang = float(abs(p.getAxisAngleFromQuaternion(
                p.getDifferenceQuaternion(orn0, orn1, physicsClientId=self.cid), physicsClientId=self.cid)[1]))
            ang = min(ang, abs(2 * math.pi - ang))
            if d > MOVE_TOL_M or ang > TURN_TOL_RAD:
                side.append(SideEffect(object=n, moved_m=round(d, 4), rotated_rad=round(ang, 3)))
        facts1 = self.facts()
        if side:
            obs += " Side effects: " + ", ".join(f"{s.object} moved {s.moved_m * 100:.1f} cm" for s in side) + "."
        return SkillResult(
            world=self.name, skill=skill, args=shown_args, success=success, observation=obs, error=error, hint=hint,
            facts=facts1, added=sorted(set(facts1) - facts0), removed=sorted(facts0 - set(facts1)), side_effects=side,
            metrics=SkillMetrics(sim_steps=self.steps - steps0, sim_time_s=round((self.steps - steps0) * DT, 4),
                                 wall_s=round(time.perf_counter() - t0, 4), ik_calls=self.ik_calls - ik0),
        )
