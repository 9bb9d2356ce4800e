"""Kitchen world (a stand-in for the paper's VirtualHome task), built from ``createMultiBody`` boxes.

A fridge and a microwave (hollow boxes with a revolute door link; limits set with changeDynamics),
a counter under the microwave, a kitchen table, items (salmon, pie) and a kinematic agent with one
hand. ``grab`` attaches the item to the hand point (carried kinematically, collisions off);
``put_in``/``put_on`` release it at a free spot and let it settle. A door is open at >= 1.2 rad and
closed at <= 0.05 rad. ``heated`` is physical: simulated time inside a closed, switched-on microwave.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pybullet_data

from tapas_mcp.world.base import DT, BaseWorld
from tapas_mcp.world.models import ObjectState
from tapas_mcp.world.skills import SkillFailure, skill
from tapas_mcp.world.tasks import PAPER_TASK_PLAN  # noqa: F401  (re-exported)

__all__ = ["KitchenWorld", "OPEN_RAD", "CLOSED_RAD", "HEAT_S", "PAPER_TASK_PLAN"]

OPEN_RAD = 1.2
CLOSED_RAD = 0.05
HEAT_S = 5.0  # seconds of sim time in a closed, running microwave until an item counts as heated
WALK_SPEED = 1.5  # m/s
NEAR_M = 0.35
REACH_M = 1.1  # hand reach from the agent's position (xy)
HAND_Z = 1.0
WALL = 0.03

# container geometry: centre (x, y), size (wx, wy, h), base z, shelf z (interior floor heights)
_CONTAINERS = {
    "fridge": {"center": (0.0, 2.0), "size": (0.7, 0.6, 1.6), "z0": 0.0, "shelves": (0.8, 0.06),
               "color": (0.92, 0.92, 0.95, 1), "stand": (0.0, 1.15)},
    "microwave": {"center": (1.2, 2.0), "size": (0.5, 0.4, 0.3), "z0": 0.9, "shelves": (0.93,),
                  "color": (0.3, 0.3, 0.32, 1), "stand": (1.2, 1.25)},
}
_SURFACES = {
    "table": {"center": (0.6, 0.3), "size": (1.0, 0.7), "height": 0.75, "color": (0.55, 0.35, 0.2, 1),
              "stand": (0.6, -0.35)},
    "counter": {"center": (1.2, 2.0), "size": (0.8, 0.6), "height": 0.9, "color": (0.7, 0.7, 0.6, 1),
                "stand": (1.2, 1.25)},
}
_ITEMS = {
    "salmon": {"shape": "box", "size": (0.18, 0.08, 0.04), "color": (0.98, 0.5, 0.45, 1), "mass": 0.3},
    "pie": {"shape": "cylinder", "size": (0.16, 0.16, 0.04), "color": (0.8, 0.6, 0.3, 1), "mass": 0.4},
}
# scenario -> item -> (where, x offset)
_SCENARIOS = {
    "default": {"salmon": ("fridge", -0.12), "pie": ("fridge", 0.12)},
    "on_table": {"salmon": ("table", -0.2), "pie": ("table", 0.2)},
}


class KitchenWorld(BaseWorld):
    """Fridge, microwave, counter, table, salmon, pie and an agent (walk_to, open, close, grab, ...)."""

    name = "kitchen"
    scenarios = tuple(_SCENARIOS)
    aliases = {"kitchentable": "table", "kitchen_table": "table", "kitchencounter": "counter",
               "kitchen_counter": "counter", "oven": "microwave", "refrigerator": "fridge"}

    def build(self, scenario: str, options: dict) -> None:
        c = self.cid
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        p.loadURDF("plane.urdf", physicsClientId=c)
        self.doors: dict[str, int] = {}
        self.switched_on = False
        self.held: str | None = None
        self.heat: dict[str, float] = {n: 0.0 for n in _ITEMS}
        self.kinds = {}
        for name, s in _SURFACES.items():
            (cx, cy), (wx, wy), h = s["center"], s["size"], s["height"]
            half = [wx / 2, wy / 2, h / 2]
            p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c),
                              p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=s["color"], physicsClientId=c),
                              [cx, cy, h / 2], physicsClientId=c)
            self.kinds[name] = "surface"
        for name, spec in _CONTAINERS.items():
            self.doors[name] = self._hollow_box(name, spec)
            self.kinds[name] = "container"
        for name, where in _SCENARIOS[scenario].items():
            self._add_item(name, *where)
        # the agent: visual only (no collision shape), moved kinematically
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=0.12, length=1.6, rgbaColor=[0.2, 0.5, 0.9, 0.8],
                                  physicsClientId=c)
        self.agent = p.createMultiBody(0, -1, vis, [0.6, 0.9, 0.8], physicsClientId=c)
        self.agent_xy = np.array([0.6, 0.9])
        self.agent_yaw = math.pi / 2
        self.step(30)

    def _hollow_box(self, name: str, spec: dict) -> int:
        c = self.cid
        (cx, cy), (wx, wy, h), z0 = spec["center"], spec["size"], spec["z0"]
        t = WALL
        # walls relative to the base origin at (cx, cy, z0 + h/2); the front (-y) is the door
        parts = [
            ([wx / 2, t / 2, h / 2], [0, wy / 2 - t / 2, 0]),  # back
            ([t / 2, wy / 2, h / 2], [-wx / 2 + t / 2, 0, 0]),  # left
            ([t / 2, wy / 2, h / 2], [wx / 2 - t / 2, 0, 0]),  # right
            ([wx / 2, wy / 2, t / 2], [0, 0, h / 2 - t / 2]),  # top
            ([wx / 2, wy / 2, t / 2], [0, 0, -h / 2 + t / 2]),  # bottom
        ]
        for shelf in spec["shelves"]:
            rel = shelf - (z0 + h / 2) - t / 2
            if -h / 2 + t < rel < h / 2 - t:
                parts.append(([wx / 2 - t, wy / 2 - t, t / 2], [0, 0, rel]))
        col = p.createCollisionShapeArray([p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts],
                                          collisionFramePositions=[q[1] for q in parts], physicsClientId=c)
        vis = p.createVisualShapeArray([p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts],
                                       visualFramePositions=[q[1] for q in parts],
                                       rgbaColors=[spec["color"]] * len(parts), physicsClientId=c)
        door_half = [wx / 2, t / 2, h / 2]
        door_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=door_half, collisionFramePosition=[wx / 2, 0, 0],
                                          physicsClientId=c)
        door_rgba = [min(1.0, v * 0.85) for v in spec["color"][:3]] + [1]
        door_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=door_half, visualFramePosition=[wx / 2, 0, 0],
                                       rgbaColor=door_rgba, physicsClientId=c)
        body = p.createMultiBody(
            0, col, vis, [cx, cy, z0 + h / 2],
            linkMasses=[2.0], linkCollisionShapeIndices=[door_col], linkVisualShapeIndices=[door_vis],
            linkPositions=[[-wx / 2, -wy / 2 - t / 2, 0]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[wx / 2, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[p.JOINT_REVOLUTE], linkJointAxis=[[0, 0, -1]],
            physicsClientId=c)
        p.changeDynamics(body, 0, jointLowerLimit=0.0, jointUpperLimit=1.6, jointDamping=0.5, physicsClientId=c)
        p.setJointMotorControl2(body, 0, p.POSITION_CONTROL, targetPosition=0.0, force=40, physicsClientId=c)
        self.props[name] = {"body": body}
        return body

    def _add_item(self, name: str, where: str, dx: float) -> None:
        c = self.cid
        spec = _ITEMS[name]
        sx, sy, sz = spec["size"]
        if spec["shape"] == "cylinder":
            col = p.createCollisionShape(p.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=spec["color"], physicsClientId=c)
        else:
            half = [sx / 2, sy / 2, sz / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=spec["color"], physicsClientId=c)
        jitter = self.rng.uniform(-0.01, 0.01, size=2)  # seeded: a seed is an episode
        x, y, z = self._spot(where, dx + float(jitter[0]), float(jitter[1]))
        body = p.createMultiBody(spec["mass"], col, vis, [x, y, z + sz / 2 + 0.002], physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=0.9, physicsClientId=c)
        self.objects[name] = body
        self.kinds[name] = "item"
        self.props[name] = {"color": None, "shape": spec["shape"]}

    def _spot(self, where: str, dx: float, dy: float = 0.0) -> tuple[float, float, float]:
        if where in _CONTAINERS:
            spec = _CONTAINERS[where]
            (cx, cy) = spec["center"]
            return cx + dx, cy + dy, spec["shelves"][0]
        spec = _SURFACES[where]
        (cx, cy) = spec["center"]
        if where == "counter":  # the free part of the counter is in front of the microwave
            return cx + dx, cy - 0.25 + dy, spec["height"]
        return cx + dx, cy + dy, spec["height"]

    # ------------------------------------------------------------------ kinds
    def objects_of(self, typ: str) -> list[str]:
        if typ == "location":
            return sorted(set(self.kinds))
        if typ == "appliance":
            return ["microwave"]
        if typ == "place":  # where an item can go: containers and surfaces
            return sorted(n for n, k in self.kinds.items() if k in ("container", "surface"))
        return super().objects_of(typ)

    def camera(self, view: str = "default"):
        if view == "agent":  # first person: from the agent's head along its heading
            eye = [float(self.agent_xy[0]), float(self.agent_xy[1]), 1.55]
            tgt = [eye[0] + 1.5 * math.cos(self.agent_yaw), eye[1] + 1.5 * math.sin(self.agent_yaw), 0.8]
            return eye, tgt, 70.0, 8.0
        if view == "top":
            return [0.6, 1.0, 4.5], [0.6, 1.001, 0.0], 50.0, 8.0
        return [-0.9, -1.3, 2.6], [0.65, 1.0, 0.6], 55.0, 8.0

    # ------------------------------------------------------------------ geometry / facts
    def door_angle(self, name: str) -> float:
        return float(p.getJointState(self.doors[name], 0, physicsClientId=self.cid)[0])

    def interior(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        spec = _CONTAINERS[name]
        (cx, cy), (wx, wy, h), z0 = spec["center"], spec["size"], spec["z0"]
        return (np.array([cx - wx / 2 + WALL, cy - wy / 2, z0 + WALL]),
                np.array([cx + wx / 2 - WALL, cy + wy / 2 - WALL, z0 + h - WALL]))

    def inside(self, item: str, container: str) -> bool:
        if item == self.held:
            return False
        pos, _ = self.pose(item)
        lo, hi = self.interior(container)
        return bool(np.all(pos > lo) and np.all(pos < hi))

    def on_surface(self, item: str, surface: str) -> bool:
        if item == self.held:
            return False
        spec = _SURFACES[surface]
        (cx, cy), (wx, wy), h = spec["center"], spec["size"], spec["height"]
        lo, _ = self.aabb(self.objects[item])
        pos, _ = self.pose(item)
        if surface == "counter" and any(self.inside(item, c) for c in _CONTAINERS):
            return False
        return abs(lo[2] - h) < 0.015 and abs(pos[0] - cx) < wx / 2 and abs(pos[1] - cy) < wy / 2

    def near(self, name: str) -> bool:
        stand = self._stand(name)
        return float(np.linalg.norm(self.agent_xy - np.array(stand))) < NEAR_M

    def _stand(self, name: str) -> tuple[float, float]:
        if name in _CONTAINERS:
            return _CONTAINERS[name]["stand"]
        if name in _SURFACES:
            return _SURFACES[name]["stand"]
        return self._stand(self.location_of(name))

    def location_of(self, item: str) -> str:
        for c in _CONTAINERS:
            if self.inside(item, c):
                return c
        for s in _SURFACES:
            if self.on_surface(item, s):
                return s
        pos, _ = self.pose(item)
        best = min(list(_CONTAINERS) + list(_SURFACES),
                   key=lambda n: math.dist(pos[:2], (_CONTAINERS.get(n) or _SURFACES[n])["center"]))
        return best

    def facts(self) -> list[str]:
        out = []
        for c in _CONTAINERS:
            a = self.door_angle(c)
            if a >= OPEN_RAD:
                out.append(f"(is_open {c})")
            elif a <= CLOSED_RAD:
                out.append(f"(closed {c})")
        if self.switched_on:
            out.append("(is_on microwave)")
        for n in list(_CONTAINERS) + list(_SURFACES):
            if self.near(n):
                out.append(f"(near {n})")
        for item in self.objects:
            for c in _CONTAINERS:
                if self.inside(item, c):
                    out.append(f"(inside {item} {c})")
            for s in _SURFACES:
                if self.on_surface(item, s):
                    out.append(f"(on {item} {s})")
            if self.heat[item] >= HEAT_S - 1e-9:
                out.append(f"(heated {item})")
        out.append(f"(holding {self.held})" if self.held else "(handempty)")
        return sorted(out)

    def object_states(self) -> list[ObjectState]:
        out = super().object_states()
        for o in out:
            o.extra = {"heat_s": round(self.heat.get(o.name, 0.0), 3), "location": self.location_of(o.name)
                       if o.name != self.held else "hand"}
        out.append(ObjectState(name="agent", kind="agent", position=[float(self.agent_xy[0]), float(self.agent_xy[1]), 0.0],
                               yaw=round(self.agent_yaw, 4)))
        for c in _CONTAINERS:
            out.append(ObjectState(name=c, kind="container", position=[*_CONTAINERS[c]["center"], _CONTAINERS[c]["z0"]],
                                   extra={"door_rad": round(self.door_angle(c), 4),
                                          **({"switched_on": self.switched_on} if c == "microwave" else {})}))
        return out

    # ------------------------------------------------------------------ stepping hooks
    def hand_point(self) -> np.ndarray:
        return np.array([self.agent_xy[0] + 0.3 * math.cos(self.agent_yaw),
                         self.agent_xy[1] + 0.3 * math.sin(self.agent_yaw), HAND_Z])

    def before_step(self) -> None:
        if self.held:
            p.resetBasePositionAndOrientation(self.objects[self.held], self.hand_point().tolist(),
                                              p.getQuaternionFromEuler([0, 0, self.agent_yaw]), physicsClientId=self.cid)
            p.resetBaseVelocity(self.objects[self.held], [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)

    def after_steps(self, n: int) -> None:
        if self.switched_on and self.door_angle("microwave") <= CLOSED_RAD:
            for item in self.objects:
                if self.inside(item, "microwave"):
                    self.heat[item] += n * DT

    # ------------------------------------------------------------------ skill bodies
    def do_walk(self, target: str) -> str:
        goal = np.array(self._stand(target))
        look = np.array((_CONTAINERS.get(target) or _SURFACES.get(target) or {"center": None})["center"]
                        if target in _CONTAINERS or target in _SURFACES else self.pose(target)[0][:2])
        start = self.agent_xy.copy()
        dist = float(np.linalg.norm(goal - start))
        n = max(1, math.ceil(dist / WALK_SPEED / DT))
        yaw0 = self.agent_yaw
        yaw1 = math.atan2(look[1] - goal[1], look[0] - goal[0])
        dyaw = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
        for k in range(1, n + 1):
            a = k / n
            self.agent_xy = start + (goal - start) * a
            self.agent_yaw = yaw0 + dyaw * a
            p.resetBasePositionAndOrientation(self.agent, [*self.agent_xy, 0.8],
                                              p.getQuaternionFromEuler([0, 0, self.agent_yaw]), physicsClientId=self.cid)
            self.step(1)
        if not self.near(target):  # pragma: no cover - walking is kinematic
            raise SkillFailure("unreachable", f"the agent could not get near {target}")
        return f"Walked to the {target} ({dist:.1f} m)."

    def _need_near(self, name: str) -> None:
        if not self.near(name):
            raise SkillFailure("not_near", f"the agent is not near the {name}", hint=f"walk_to({name}) first")

    def _drive_door(self, name: str, target: float) -> float:
        body = self.doors[name]
        p.setJointMotorControl2(body, 0, p.POSITION_CONTROL, targetPosition=target, force=40, maxVelocity=2.0,
                                physicsClientId=self.cid)
        for _ in range(60):
            self.step(8)
            a = self.door_angle(name)
            if (target > 0.5 and a >= target - 0.08) or (target < 0.5 and a <= 0.02):
                break
        return self.door_angle(name)

    def do_open(self, container: str) -> str:
        self._need_near(container)
        if self.door_angle(container) >= OPEN_RAD:
            raise SkillFailure("already_open", f"the {container} is already open")
        a = self._drive_door(container, 1.5)
        if a < OPEN_RAD:
            raise SkillFailure("blocked", f"the {container} door stopped at {a:.2f} rad")
        return f"Opened the {container} (door at {a:.2f} rad)."

    def do_close(self, container: str) -> str:
        self._need_near(container)
        if self.door_angle(container) <= CLOSED_RAD:
            raise SkillFailure("already_closed", f"the {container} is already closed")
        a = self._drive_door(container, 0.0)
        if a > CLOSED_RAD:
            raise SkillFailure("blocked", f"the {container} door is blocked at {a:.2f} rad")
        return f"Closed the {container}."

    def do_grab(self, item: str) -> tuple[str, set[str]]:
        if self.held == item:
            raise SkillFailure("hand_full", f"already holding the {item}")
        if self.held:
            raise SkillFailure("hand_full", f"the hand holds the {self.held}", hint=f"put the {self.held} somewhere first")
        where = self.location_of(item)
        pos, _ = self.pose(item)
        if float(np.linalg.norm(pos[:2] - self.agent_xy)) > REACH_M or not self.near(where):
            raise SkillFailure("not_near", f"the {item} is out of reach (it is at the {where})", hint=f"walk_to({where})")
        if where in _CONTAINERS and self.inside(item, where) and self.door_angle(where) < OPEN_RAD:
            raise SkillFailure("container_closed", f"the {item} is in the {where}, whose door is closed",
                               hint=f"open({where}) first")
        p.setCollisionFilterGroupMask(self.objects[item], -1, 0, 0, physicsClientId=self.cid)
        self.held = item
        self.step(10)
        return f"Grabbed the {item} from the {where}.", {item}

    def _release(self, item: str, spot: tuple[float, float, float]) -> None:
        body = self.objects[item]
        lo, hi = self.aabb(body)
        half_h = (hi[2] - lo[2]) / 2
        self.held = None
        p.resetBasePositionAndOrientation(body, [spot[0], spot[1], spot[2] + half_h + 0.003],
                                          p.getQuaternionFromEuler([0, 0, 0]), physicsClientId=self.cid)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)
        p.setCollisionFilterGroupMask(body, -1, 1, -1, physicsClientId=self.cid)
        self.step(60)

    def _free_spot(self, item: str, where: str) -> tuple[float, float, float]:
        others = [self.pose(o)[0] for o in self.objects if o != item and o != self.held]
        offsets = (0.0, -0.14, 0.14, -0.28, 0.28) if where in _SURFACES else (0.0, -0.14, 0.14)
        for dx in offsets:
            for dy in ((0.0, 0.15, -0.15) if where == "table" else (0.0,)):
                x, y, z = self._spot(where, dx, dy)
                if all(math.dist((x, y), q[:2]) > 0.17 or abs(q[2] - z) > 0.2 for q in others):
                    return x, y, z
        raise SkillFailure("no_space", f"no free spot in/on the {where}")

    def do_put_in(self, item: str, container: str) -> tuple[str, set[str]]:
        if self.held != item:
            raise SkillFailure("not_holding", f"the agent does not hold the {item}", hint=f"grab({item}) first")
        self._need_near(container)
        if self.door_angle(container) < OPEN_RAD:
            raise SkillFailure("container_closed", f"the {container} is closed", hint=f"open({container}) first")
        self._release(item, self._free_spot(item, container))
        if not self.inside(item, container):
            raise SkillFailure("place_unstable", f"the {item} did not stay in the {container}")
        return f"Put the {item} in the {container}.", {item}

    def do_put_on(self, item: str, surface: str) -> tuple[str, set[str]]:
        if self.held != item:
            raise SkillFailure("not_holding", f"the agent does not hold the {item}", hint=f"grab({item}) first")
        self._need_near(surface)
        self._release(item, self._free_spot(item, surface))
        if not self.on_surface(item, surface):
            raise SkillFailure("place_unstable", f"the {item} did not stay on the {surface}")
        return f"Put the {item} on the {surface}.", {item}

    def do_switch(self, appliance: str, on: bool) -> str:
        self._need_near(appliance)
        if on and self.door_angle(appliance) > CLOSED_RAD:
            note = " (it does not heat while the door is open)"
        else:
            note = ""
        was = self.switched_on
        self.switched_on = on
        self.step(5)
        state = "on" if on else "off"
        return (f"The {appliance} was already {state}." if was == on else f"Switched the {appliance} {state}{note}.")

    def do_wait(self, seconds: float) -> str:
        if not 0 < seconds <= 120:
            raise SkillFailure("bad_args", "seconds must be in (0, 120]")
        self.step(int(round(seconds / DT)))
        return f"Waited {seconds:g} s."


# ---------------------------------------------------------------------- skill functions (registry)
K = "kitchen"


@skill(K, "walk_to")
def walk_to(world: KitchenWorld, target: str):
    return world.do_walk(target)


@skill(K, "open")
def open_(world: KitchenWorld, container: str):
    return world.do_open(container)


@skill(K, "close")
def close(world: KitchenWorld, container: str):
    return world.do_close(container)


@skill(K, "grab")
def grab(world: KitchenWorld, item: str):
    return world.do_grab(item)


@skill(K, "put_in")
def put_in(world: KitchenWorld, item: str, container: str):
    return world.do_put_in(item, container)


@skill(K, "put_on")
def put_on(world: KitchenWorld, item: str, surface: str):
    return world.do_put_on(item, surface)


@skill(K, "switch_on")
def switch_on(world: KitchenWorld, appliance: str):
    return world.do_switch(appliance, True)


@skill(K, "switch_off")
def switch_off(world: KitchenWorld, appliance: str):
    return world.do_switch(appliance, False)


@skill(K, "wait")
def wait(world: KitchenWorld, seconds: float = 5.0):
    return world.do_wait(seconds)
