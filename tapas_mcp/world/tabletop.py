"""Tabletop world: a Franka Panda (pybullet_data) at a table with coloured blocks of given sizes.

Skills (``skills/tabletop.json``): pick, place, stack, unstack, pick_up, put_down, home.
Grasps are real: IK on a second DIRECT client (one null-space call, then plain refinement), travel
at a safe height, fingers close with a moderate force and the contact of both fingers is checked;
then a fixed constraint (weld) carries the block and is removed before the fingers open. After a
place the world settles and the block and the tower under it must stay put (else ``place_unstable``).
"""

from __future__ import annotations

import math
import numpy as np
import pybullet as p
import pybullet_data

from tapas_mcp.world.base import DT, BaseWorld, tilt_of
from tapas_mcp.world.skills import SkillFailure, skill

__all__ = ["TabletopWorld", "COLORS"]

COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.15, 0.15, 1), "green": (0.15, 0.7, 0.2, 1), "blue": (0.15, 0.3, 0.85, 1),
    "yellow": (0.95, 0.85, 0.1, 1), "orange": (0.95, 0.5, 0.1, 1), "purple": (0.55, 0.2, 0.7, 1),
    "white": (0.95, 0.95, 0.95, 1), "black": (0.1, 0.1, 0.1, 1), "grey": (0.5, 0.5, 0.5, 1),
    "cyan": (0.1, 0.8, 0.85, 1), "pink": (0.95, 0.5, 0.7, 1), "brown": (0.5, 0.3, 0.15, 1),
}

HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
ARM = list(range(7))
FINGERS = (9, 10)
EE = 11
LOWER = [-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671]
UPPER = [2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671]
TABLE_X, TABLE_Y = (-0.2, 1.0), (-0.7, 0.7)
MAX_OPEN = 0.08  # gripper opening (m)
FINGER_HALF_T = 0.006  # half the finger thickness along the opening direction
RELEASE_GAP = 0.01  # how far each finger opens beyond the block's face to release it
REACH_M = 0.82  # from the shoulder
SHOULDER = np.array([0.0, 0.0, 0.333])
Z_TOL = 0.012
WAYPOINT_M = 0.04
STEPS_PER_WAYPOINT = 14
SETTLE_STEPS = 90  # after a place (0.375 s)
PLACE_NOISE_M = 0.003  # seeded placement error per axis

# scenario blocks: (name, colour, size, shape, x, y, on)
_SCENARIOS: dict[str, list[tuple]] = {
    "three_blocks": [("red", "red", 0.05, "cube"), ("green", "green", 0.05, "cube"), ("blue", "blue", 0.05, "cube")],
    "sizes": [("red", "red", 0.04, "cube"), ("green", "green", 0.05, "cube"), ("blue", "blue", 0.06, "cube")],
    "colours": [("red", "red", 0.05, "cube"), ("green", "green", 0.05, "cube"), ("blue", "blue", 0.05, "cube"),
                ("yellow", "yellow", 0.05, "cube")],
    "stacked": [("blue", "blue", 0.05, "cube", 0.5, 0.0), ("green", "green", 0.05, "cube", None, None, "blue"),
                ("red", "red", 0.05, "cube", None, None, "green"), ("yellow", "yellow", 0.05, "cube", 0.5, -0.2)],
    "hard": [("red", "red", 0.05, "cube", 0.45, 0.15), ("crate", "orange", 0.09, "cube", 0.55, -0.2),
             ("ball", "white", 0.05, "sphere", 0.45, -0.05), ("far", "grey", 0.05, "cube", 0.97, 0.0)],
    "cramped": [("black", "black", 0.05, "cube", 0.5, 0.0), ("n1", "red", 0.05, "cube", 0.56, 0.0),
                ("n2", "green", 0.05, "cube", 0.44, 0.0), ("n3", "blue", 0.05, "cube", 0.5, 0.06),
                ("n4", "yellow", 0.05, "cube", 0.5, -0.06)],
}


class TabletopWorld(BaseWorld):
    """Franka Panda + blocks. ``options={"blocks": [{name, color, size, shape, x, y, on}, ...]}`` overrides."""

    name = "tabletop"
    scenarios = tuple(_SCENARIOS) + ("custom",)

    def __init__(self, *, gui: bool = False) -> None:
        super().__init__(gui=gui)
        self.ik_cid = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.ik_cid)
        self.ik_robot = p.loadURDF("franka_panda/panda.urdf", useFixedBase=True, physicsClientId=self.ik_cid)
        self.held: str | None = None
        self.weld: int | None = None
        self.sizes: dict[str, float] = {}
        self.shapes: dict[str, str] = {}
        self.allowed_contacts: set[int] = set()

    def close(self) -> None:
        try:
            p.disconnect(self.ik_cid)
        except Exception:
            pass
        super().close()

    # ------------------------------------------------------------------ building
    def build(self, scenario: str, options: dict) -> None:
        c = self.cid
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        self.held, self.weld = None, None
        self.sizes, self.shapes = {}, {}
        p.loadURDF("plane.urdf", [0, 0, -0.7], physicsClientId=c)
        half = [(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, 0.025]
        self.table = p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c),
            p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.6, 0.45, 0.3, 1], physicsClientId=c),
            [sum(TABLE_X) / 2, sum(TABLE_Y) / 2, -0.025], physicsClientId=c)
        p.changeDynamics(self.table, -1, lateralFriction=0.8, physicsClientId=c)
        self.kinds = {"table": "table"}
        self.robot = p.loadURDF("franka_panda/panda.urdf", useFixedBase=True, physicsClientId=c)
        for j, q in zip(ARM, HOME):
            p.resetJointState(self.robot, j, q, physicsClientId=c)
        for f in FINGERS:
            p.resetJointState(self.robot, f, 0.04, physicsClientId=c)
            p.changeDynamics(self.robot, f, lateralFriction=1.2, physicsClientId=c)
        self.target_q = list(HOME)
        self.finger_target = 0.04
        self._command()
        specs = options.get("blocks") if scenario == "custom" else None
        if scenario == "custom" and not specs:
            raise SkillFailure("bad_args", "scenario 'custom' needs options.blocks")
        if specs is None:
            specs = [dict(zip(("name", "color", "size", "shape", "x", "y", "on"), s)) for s in _SCENARIOS[scenario]]
        self._place_blocks(specs)
        self.step(60)

    def _place_blocks(self, specs: list[dict]) -> None:
        c = self.cid
        placed: list[tuple[float, float]] = []
        for s in specs:
            x, y = s.get("x"), s.get("y")
            if x is not None and y is not None:
                placed.append((x, y))
        slots = [(x, y) for x in (0.4, 0.52, 0.64) for y in (-0.27, -0.13, 0.01, 0.15, 0.29)]
        order = self.rng.permutation(len(slots))
        k = 0
        if len(specs) > 40:
            raise SkillFailure("bad_args", "at most 40 blocks")
        for s in specs:
            if not isinstance(s, dict) or not isinstance(s.get("name"), str) or not s["name"].strip():
                raise SkillFailure("bad_args", "each block needs a name (string)",
                                   hint="block fields: name, color, size (m), shape (cube|sphere), x, y, on, mass")
            name = s["name"].strip().lower()
            if name in self.kinds:
                raise SkillFailure("bad_args", f"duplicate object name {name!r}")
            try:
                size = float(s.get("size") or 0.05)
                for key in ("x", "y", "mass"):
                    if s.get(key) is not None:
                        float(s[key])
            except (TypeError, ValueError):
                raise SkillFailure("bad_args", f"block {name}: size, x, y and mass must be numbers") from None
            if not 0.02 <= size <= 0.12:
                raise SkillFailure("bad_args", f"block {name}: size must be within 0.02-0.12 m")
            if s.get("on") is not None and str(s["on"]).lower() not in self.objects:
                raise SkillFailure("bad_args", f"block {name}: 'on' names no earlier block ({s['on']!r})")
            if s.get("shape", "cube") not in (None, "cube", "sphere"):
                raise SkillFailure("bad_args", f"block {name}: shape must be cube or sphere")
            shape = s.get("shape") or "cube"
            color = s.get("color") or name
            rgba = COLORS.get(color, (0.7, 0.7, 0.7, 1))
            yaw = float(self.rng.uniform(-0.35, 0.35)) if shape == "cube" else 0.0
            on = str(s["on"]).lower() if s.get("on") else None
            if on:
                below = self.objects[on]
                bpos, born = p.getBasePositionAndOrientation(below, physicsClientId=c)
                x, y, z = bpos[0], bpos[1], bpos[2] + self.sizes[on] / 2 + size / 2 + 0.001
                yaw = p.getEulerFromQuaternion(born)[2]
            else:
                x, y = s.get("x"), s.get("y")
                if x is None or y is None:
                    while True:
                        sx, sy = slots[order[k % len(slots)]]
                        k += 1
                        if all(math.dist((sx, sy), q) > 0.11 for q in placed) or k > 3 * len(slots):
                            break
                    x, y = sx + float(self.rng.uniform(-0.02, 0.02)), sy + float(self.rng.uniform(-0.02, 0.02))
                    placed.append((x, y))
                z = size / 2 + 0.0005
            if shape == "sphere":
                col = p.createCollisionShape(p.GEOM_SPHERE, radius=size / 2, physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_SPHERE, radius=size / 2, rgbaColor=rgba, physicsClientId=c)
            else:
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[size / 2] * 3, physicsClientId=c)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[size / 2] * 3, rgbaColor=rgba, physicsClientId=c)
            body = p.createMultiBody(float(s.get("mass") or 0.1), col, vis, [x, y, z],
                                     p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=c)
            p.changeDynamics(body, -1, lateralFriction=0.8, rollingFriction=0.0005, spinningFriction=0.001,
                             physicsClientId=c)
            self.objects[name] = body
            self.kinds[name] = "block"
            self.sizes[name] = size
            self.shapes[name] = shape
            self.props[name] = {"color": color, "shape": shape, "edge_m": size}

    def objects_of(self, typ: str) -> list[str]:
        if typ == "support":
            return sorted(self.objects) + ["table"]
        return super().objects_of(typ)

    def camera(self, view: str = "default"):
        if view == "top":
            return [0.5, 0.0, 1.3], [0.5, 0.001, 0.0], 45.0, 5.0
        if view == "front":
            return [1.3, 0.0, 0.25], [0.45, 0.0, 0.1], 40.0, 5.0
        return [1.05, 0.42, 0.45], [0.5, 0.0, 0.1], 50.0, 5.0

    # ------------------------------------------------------------------ geometry / facts
    def _bottom_top(self, name: str) -> tuple[float, float]:
        pos, _ = self.pose(name)
        h = self.sizes[name] / 2
        return float(pos[2] - h), float(pos[2] + h)

    def on_pairs(self) -> list[tuple[str, str]]:
        out = []
        for a in self.objects:
            if a == self.held:
                continue
            pa, oa = self.pose(a)
            if self.shapes[a] == "cube" and tilt_of(oa) > 0.25:
                continue
            ba, _ = self._bottom_top(a)
            for b in self.objects:
                if b == a or b == self.held:
                    continue
                pb, _ = self.pose(b)
                _, tb = self._bottom_top(b)
                if abs(ba - tb) < Z_TOL and np.linalg.norm(pa[:2] - pb[:2]) < 0.6 * self.sizes[b] + 0.01:
                    out.append((a, b))
        return out

    def on_table(self, name: str) -> bool:
        if name == self.held:
            return False
        pos, orn = self.pose(name)
        b, _ = self._bottom_top(name)
        inside = TABLE_X[0] < pos[0] < TABLE_X[1] and TABLE_Y[0] < pos[1] < TABLE_Y[1]
        upright = self.shapes[name] != "cube" or tilt_of(orn) < 0.25
        return inside and upright and abs(b) < Z_TOL

    def facts(self) -> list[str]:
        pairs = self.on_pairs()
        covered = {b for _, b in pairs}
        out = [f"(on {a} {b})" for a, b in pairs]
        for n in self.objects:
            if self.on_table(n):
                out.append(f"(on-table {n})")
            if n != self.held and n not in covered:
                out.append(f"(clear {n})")
            pos, _ = self.pose(n)
            if pos[2] < -0.3:
                out.append(f"(on-floor {n})")
        out.append(f"(holding {self.held})" if self.held else "(handempty)")
        return sorted(out)

    def ee(self) -> tuple[np.ndarray, tuple[float, ...]]:
        s = p.getLinkState(self.robot, EE, computeForwardKinematics=1, physicsClientId=self.cid)
        return np.array(s[4]), s[5]

    def arm_q(self) -> list[float]:
        return [p.getJointState(self.robot, j, physicsClientId=self.cid)[0] for j in ARM]

    # ------------------------------------------------------------------ IK and motion
    def ik(self, pos, orn, seed: list[float] | None = None) -> tuple[list[float], float]:
        """IK on the second client: one null-space call, then plain refinement. Returns (q, error m)."""
        ic, r = self.ik_cid, self.ik_robot
        seed = seed or self.arm_q()
        for j, q in zip(ARM, seed):
            p.resetJointState(r, j, q, physicsClientId=ic)
        ranges = [u - lo for lo, u in zip(LOWER, UPPER)]
        sol = p.calculateInverseKinematics(r, EE, pos, orn, lowerLimits=LOWER + [0, 0], upperLimits=UPPER + [0.04, 0.04],
                                           jointRanges=ranges + [0.04, 0.04], restPoses=list(HOME) + [0.04, 0.04],
                                           maxNumIterations=100, physicsClientId=ic)
        self.ik_calls += 1
        err = 1.0
        q = list(sol[:7])
        for _ in range(6):
            q = [min(max(v, lo), hi) for v, lo, hi in zip(q, LOWER, UPPER)]
            for j, v in zip(ARM, q):
                p.resetJointState(r, j, v, physicsClientId=ic)
            s = p.getLinkState(r, EE, computeForwardKinematics=1, physicsClientId=ic)
            err = float(np.linalg.norm(np.array(s[4]) - np.array(pos)))
            if err < 1e-3:
                break
            sol = p.calculateInverseKinematics(r, EE, pos, orn, maxNumIterations=100, residualThreshold=1e-5,
                                               physicsClientId=ic)
            self.ik_calls += 1
            q = list(sol[:7])
        return q, err

    def _command(self) -> None:
        c = self.cid
        p.setJointMotorControlArray(self.robot, ARM, p.POSITION_CONTROL, targetPositions=self.target_q,
                                    forces=[240.0] * 7, positionGains=[0.3] * 7, physicsClientId=c)
        force = 30.0 if self.finger_target < 0.03 else 60.0
        p.setJointMotorControlArray(self.robot, list(FINGERS), p.POSITION_CONTROL,
                                    targetPositions=[self.finger_target] * 2, forces=[force] * 2, physicsClientId=c)

    def _check_contacts(self, ignore: set[str]) -> None:
        bodies = [self.robot] + ([self.objects[self.held]] if self.held else [])
        ignore_ids = {self.objects[n] for n in ignore} | {self.robot, self.table}
        if self.held:
            ignore_ids.add(self.objects[self.held])
        for b in bodies:
            for cp in p.getContactPoints(bodyA=b, physicsClientId=self.cid):
                other = cp[2]
                if other not in ignore_ids and cp[8] < -0.002:
                    name = next((n for n, i in self.objects.items() if i == other), f"body {other}")
                    raise SkillFailure("collision", f"the arm hit {name} while moving; it stopped",
                                       hint="clear the way or pick another block first")

    def move_to(self, pos, orn, *, ignore: set[str] = frozenset(), check: bool = True) -> None:
        """Cartesian straight-line motion of the grasp point, waypoints every 4 cm."""
        start, _ = self.ee()
        pos = np.asarray(pos, dtype=float)
        dist = float(np.linalg.norm(pos - start))
        n = max(1, math.ceil(dist / WAYPOINT_M))
        q_prev = list(self.target_q)
        for i in range(1, n + 1):
            wp = start + (pos - start) * (i / n)
            q, err = self.ik(wp, orn, seed=q_prev)
            if err > 0.01:
                raise SkillFailure("unreachable", f"the arm cannot reach {np.round(wp, 3).tolist()} (IK error {err * 100:.1f} cm)")
            for k in range(1, STEPS_PER_WAYPOINT + 1):
                a = k / STEPS_PER_WAYPOINT
                self.target_q = [u + (v - u) * a for u, v in zip(q_prev, q)]
                self._command()
                self.step(1)
                if check and k % 7 == 0:
                    self._check_contacts(set(ignore))
            q_prev = q
        for _ in range(15):
            self.step(4)
            if max(abs(a - b) for a, b in zip(self.arm_q(), self.target_q)) < 0.004:
                break
        if check:
            self._check_contacts(set(ignore))

    def set_fingers(self, width_each: float, steps: int = 30) -> None:
        self.finger_target = width_each
        self._command()
        self.step(steps)

    def reachable(self, pos, orn) -> bool:
        if np.linalg.norm(np.asarray(pos) - SHOULDER) > REACH_M:
            return False
        _, err = self.ik(pos, orn, seed=list(HOME))
        return err < 0.01

    def grasp_orn(self, name: str) -> tuple[float, ...]:
        """Gripper pointing down, fingers along the block face with the most clearance."""
        pos, orn = self.pose(name)
        yaw = p.getEulerFromQuaternion(orn)[2] if self.shapes[name] == "cube" else 0.0
        yaw = (yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
        best, best_clear = None, -1.0
        for cand in (yaw, yaw + math.pi / 2 if yaw < 0 else yaw - math.pi / 2):
            orn_c = p.getQuaternionFromEuler([math.pi, 0, cand])
            m = p.getMatrixFromQuaternion(orn_c)
            axis = np.array([m[1], m[4]])
            clear = self._finger_clearance(name, pos, axis)
            if clear > best_clear + 1e-6:
                best, best_clear = orn_c, clear
        if best_clear < 0.004:
            raise SkillFailure("collision", f"the fingers would hit a neighbour of {name} "
                               f"(clearance {best_clear * 100:.1f} cm on both sides)",
                               hint="move the neighbouring blocks away first")
        return best

    def _finger_clearance(self, name: str, pos: np.ndarray, axis: np.ndarray, opening: float = 0.04) -> float:
        """Free space (m) between the fingers (open to ``opening`` each, ~12 mm thick) and any neighbour."""
        half = self.sizes[name] / 2
        clear = 1.0
        for sign in (1, -1):
            finger = pos[:2] + sign * axis * (opening + FINGER_HALF_T)
            for other in self.objects:
                if other == name or other == self.held:
                    continue
                lo, hi = self.aabb(self.objects[other])
                if hi[2] < pos[2] - half + 0.008 or lo[2] > pos[2] + half + 0.09:
                    continue
                dx = max(lo[0] - finger[0], 0, finger[0] - hi[0])
                dy = max(lo[1] - finger[1], 0, finger[1] - hi[1])
                clear = min(clear, math.hypot(dx, dy) - FINGER_HALF_T)
        return clear

    def travel_z(self) -> float:
        tops = [self.aabb(b)[1][2] for n, b in self.objects.items() if n != self.held]
        held = self.sizes[self.held] if self.held else 0.0
        return max([0.0] + tops) + held + 0.09

    def finger_contact(self, name: str) -> bool:
        body = self.objects[name]
        return all(p.getContactPoints(self.robot, body, f, -1, physicsClientId=self.cid) for f in FINGERS)

    # ------------------------------------------------------------------ skill bodies
    def do_pick(self, block: str) -> tuple[str, set[str]]:
        if self.held == block:
            raise SkillFailure("hand_full", f"already holding {block}")
        if self.held:
            raise SkillFailure("hand_full", f"the hand holds {self.held}", hint=f"place {self.held} first")
        above = [a for a, b in self.on_pairs() if b == block]
        if above:
            raise SkillFailure("not_clear", f"{block} is not clear: {', '.join(above)} on it",
                               hint=f"unstack {above[0]} first")
        if self.sizes[block] > MAX_OPEN - 0.008:
            raise SkillFailure("grasp_failed", f"{block} is {self.sizes[block] * 100:.0f} cm wide; the gripper opens "
                               f"{MAX_OPEN * 100:.0f} cm", hint="this block cannot be picked")
        pos, orn_b = self.pose(block)
        if self.shapes[block] == "cube" and tilt_of(orn_b) > 0.25:
            raise SkillFailure("grasp_failed", f"{block} lies tilted ({tilt_of(orn_b):.2f} rad); no top grasp")
        bottom, top = self._bottom_top(block)
        gz = max(pos[2], bottom + 0.022)
        grasp = np.array([pos[0], pos[1], gz])
        orn = p.getQuaternionFromEuler([math.pi, 0, 0])
        if not self.reachable(grasp, orn):
            raise SkillFailure("unreachable", f"{block} at {np.round(pos, 2).tolist()} is out of the arm's reach")
        orn = self.grasp_orn(block)
        h = self.travel_z()
        cur, _ = self.ee()
        self.set_fingers(0.04, 1)
        self.move_to([cur[0], cur[1], max(h, cur[2])], orn)
        self.move_to([pos[0], pos[1], max(h, cur[2])], orn)
        self.move_to(grasp + [0, 0, 0.06], orn)
        self.move_to(grasp, orn, ignore={block})
        self.set_fingers(0.0, 40)
        if not self.finger_contact(block):
            self.set_fingers(0.04, 20)
            self.move_to(grasp + [0, 0, 0.08], orn, check=False)
            raise SkillFailure("grasp_failed", f"the fingers closed but did not hold {block}")
        e_pos, e_orn = self.ee()
        b_pos, b_orn = self.pose(block)
        inv_p, inv_o = p.invertTransform(e_pos.tolist(), e_orn)
        rel_p, rel_o = p.multiplyTransforms(inv_p, inv_o, b_pos.tolist(), b_orn)
        self.weld = p.createConstraint(self.robot, EE, self.objects[block], -1, p.JOINT_FIXED, [0, 0, 0], rel_p,
                                       [0, 0, 0], rel_o, physicsClientId=self.cid)
        p.changeConstraint(self.weld, maxForce=300, physicsClientId=self.cid)
        self.held = block
        self.move_to([grasp[0], grasp[1], self.travel_z()], orn, ignore={block})
        z1 = self.pose(block)[0][2]
        if z1 < pos[2] + 0.03:
            raise SkillFailure("grasp_failed", f"{block} did not come up with the gripper")
        return f"Picked {block} (lifted {100 * (z1 - pos[2]):.0f} cm).", {block}

    def free_spot(self, block: str) -> np.ndarray:
        size = self.sizes[block]
        cands = [(x, y) for x in (0.45, 0.55, 0.35, 0.65) for y in (0.0, 0.12, -0.12, 0.24, -0.24, 0.34, -0.34)]
        for x, y in cands:
            ok = True
            for n in self.objects:
                if n == block:
                    continue
                q, _ = self.pose(n)
                if q[2] > -0.3 and math.hypot(q[0] - x, q[1] - y) < (size + self.sizes[n]) / 2 * 1.414 + 0.06:
                    ok = False
                    break
            if ok:
                return np.array([x, y, 0.0])
        raise SkillFailure("no_space", "no free spot on the table within reach")

    def do_place(self, block: str, on: str) -> tuple[str, set[str]]:
        if self.held != block:
            raise SkillFailure("not_holding", f"the hand does not hold {block}" +
                               (f" (it holds {self.held})" if self.held else " (it is empty)"),
                               hint=f"pick {block} first")
        if on == block:
            raise SkillFailure("bad_args", f"cannot place {block} on itself")
        if on == "table":
            spot = self.free_spot(block)
            support_top = 0.0
        else:
            above = [a for a, b in self.on_pairs() if b == on]
            if above:
                raise SkillFailure("not_clear", f"{on} is not clear: {', '.join(above)} on it")
            spot, _ = self.pose(on)
            _, support_top = self._bottom_top(on)
        size = self.sizes[block]
        e_pos, e_orn = self.ee()
        b_pos, _ = self.pose(block)
        offset = e_pos - b_pos  # grasp point relative to the block centre
        # a real arm is not exact: a small seeded placement error (deterministic for a seed)
        noise = self.rng.uniform(-PLACE_NOISE_M, PLACE_NOISE_M, size=2)
        spot = np.array([spot[0] + noise[0], spot[1] + noise[1], spot[2]])
        # fingers along the axis with the most clearance at the target (turn the hand 90 deg if needed)
        e_yaw = p.getEulerFromQuaternion(e_orn)[2]
        centre = np.array([spot[0], spot[1], support_top + size / 2])
        best = None
        for dyaw in ((0.0, math.pi / 2, -math.pi / 2) if self.shapes[block] in ("cube", "sphere") else (0.0,)):
            cand = p.getQuaternionFromEuler([math.pi, 0, e_yaw + dyaw])
            m = p.getMatrixFromQuaternion(cand)
            clear = self._finger_clearance(block, centre, np.array([m[1], m[4]]), opening=size / 2 + RELEASE_GAP)
            if best is None or clear > best[0] + 0.002:
                best = (clear, dyaw, cand)
        clear, dyaw, orn = best
        for other in self.objects:  # the carried block itself must fit between the neighbours
            if other in (block, on):
                continue
            lo, hi = self.aabb(self.objects[other])
            if hi[2] < centre[2] - size / 2 + 0.008 or lo[2] > centre[2] + size / 2 + 0.09:
                continue
            dx = max(lo[0] - centre[0], 0, centre[0] - hi[0])
            dy = max(lo[1] - centre[1], 0, centre[1] - hi[1])
            if math.hypot(dx, dy) < size * 0.5 * math.sqrt(2) + 0.001:
                raise SkillFailure("collision", f"{block} would hit {other} while being placed on {on}",
                                   hint=f"move {other} away first")
        if clear < 0.004:
            raise SkillFailure("collision", f"the fingers would hit a neighbour of {on} while placing "
                               f"(clearance {clear * 100:.1f} cm)", hint="clear the space around the target first")
        cz, sz = math.cos(dyaw), math.sin(dyaw)
        offset = np.array([cz * offset[0] - sz * offset[1], sz * offset[0] + cz * offset[1], offset[2]])
        release = centre + [0, 0, 0.004] + offset
        if not self.reachable(release, orn):
            raise SkillFailure("unreachable", f"the arm cannot reach above {on}")
        h = self.travel_z()
        self.move_to([e_pos[0], e_pos[1], max(h, e_pos[2])], orn, ignore={block})
        self.move_to([release[0], release[1], max(h, e_pos[2])], orn, ignore={block})
        self.move_to(release + [0, 0, 0.05], orn, ignore={block})
        self.move_to(release, orn, ignore={block, on} if on != "table" else {block})
        p.removeConstraint(self.weld, physicsClientId=self.cid)
        self.weld, self.held = None, None
        self.set_fingers(min(0.04, size / 2 + RELEASE_GAP), 25)
        self.move_to(release + [0, 0, 0.07], orn, ignore={block}, check=False)
        tower = self._tower_below(on)
        before = {n: self.pose(n)[0] for n in tower}
        self.step(SETTLE_STEPS)
        target_xy = np.array(spot[:2])
        pos, orn_b = self.pose(block)
        drift = float(np.linalg.norm(pos[:2] - target_xy))
        moved = [n for n in tower if np.linalg.norm(self.pose(n)[0] - before[n]) > 0.01]
        supported = (block, on) in self.on_pairs() if on != "table" else self.on_table(block)
        balanced = self._supported_by_contacts(block, on)
        if moved or drift > 0.015 or not supported or not balanced:
            what = f"{block} did not stay on {on} (drift {drift * 100:.1f} cm)"
            if supported and not balanced:
                what = f"{block} is balanced on a point of {on} (its centre is not over the contact area); it will fall"
            if moved:
                what += f"; the tower below moved: {', '.join(moved)}"
            raise SkillFailure("place_unstable", what, hint="the placement is not stable; choose another support")
        return f"Placed {block} on {on}; stable after settling.", {block}

    def _supported_by_contacts(self, block: str, on: str) -> bool:
        """Static stability: the block's centre lies over the area spanned by its contacts with the support."""
        support = self.table if on == "table" else self.objects[on]
        pts = [cp[5] for cp in p.getContactPoints(self.objects[block], support, physicsClientId=self.cid)]
        if len(pts) < 3:
            return False
        xy = np.array([q[:2] for q in pts])
        centre = self.pose(block)[0][:2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        if np.any(hi - lo < 0.2 * self.sizes[block]):
            return False
        return bool(np.all(centre > lo - 0.002) and np.all(centre < hi + 0.002))

    def _tower_below(self, on: str) -> list[str]:
        out, cur = [], on
        pairs = dict(self.on_pairs())
        while cur in self.objects and cur not in out:
            out.append(cur)
            cur = pairs.get(cur)
        return out

    def do_home(self) -> str:
        cur, orn = self.ee()
        h = self.travel_z()
        if cur[2] < h:
            self.move_to([cur[0], cur[1], h], orn, ignore={self.held} if self.held else set())
        q0 = self.arm_q()
        for k in range(1, 121):
            self.target_q = [u + (v - u) * k / 120 for u, v in zip(q0, HOME)]
            self._command()
            self.step(1)
        self.step(20)
        return "The arm is at its home pose" + (f", holding {self.held}." if self.held else ".")


# ---------------------------------------------------------------------- skill functions (registry)
W = "tabletop"


@skill(W, "pick")
def pick(world: TabletopWorld, block: str):
    return world.do_pick(block)


@skill(W, "place")
def place(world: TabletopWorld, block: str, on: str):
    return world.do_place(block, on)


@skill(W, "stack")
def stack(world: TabletopWorld, block: str, on: str):
    if on == "table":
        raise SkillFailure("bad_args", "stack puts a block on another block", hint="use put_down or place(block, table)")
    return world.do_place(block, on)


@skill(W, "unstack")
def unstack(world: TabletopWorld, block: str, below: str):
    if (block, below) not in world.on_pairs():
        raise SkillFailure("not_on", f"{block} is not on {below}", hint="use pick for a block on the table")
    return world.do_pick(block)


@skill(W, "pick_up")
def pick_up(world: TabletopWorld, block: str):
    if not world.on_table(block):
        raise SkillFailure("not_on", f"{block} is not on the table", hint="use unstack or pick")
    return world.do_pick(block)


@skill(W, "put_down")
def put_down(world: TabletopWorld, block: str):
    return world.do_place(block, "table")


@skill(W, "home")
def home(world: TabletopWorld):
    return world.do_home()
