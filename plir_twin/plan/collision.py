"""Whole-robot collision checking with python-fcl (Section 3.2.2, with the robot's real shape).

The dissertation drew the robot as line segments; the twin checks the collision geoms of its MJCF
(group 3: gripper housings, rollers and plates, arm capsules, core boxes) against the uninflated
obstacle boxes and the line itself, at every 15 ms configuration of a trajectory record (commanded
or simulated). The attached gripper's contact with the line is the grip, not a collision, and is
skipped; so are the detached gripper's parts against the line while its centre is within 5 cm of it
(letting go of the line or taking hold of it, which the dissertation leaves out of its models).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import fcl
import mujoco
import numpy as np

from plir_twin.model.mjcf import upright_detached_gripper
from plir_twin.model.twin import Twin, as_twin
from plir_twin.params import Params


@dataclass
class Collision:
    time_s: float
    part: str  # the robot's collision geom
    obstacle: str  # a box name, or "line"

    def as_dict(self) -> dict:
        return {"time_s": self.time_s, "part": self.part, "obstacle": self.obstacle}


def _fcl_geometry(model: mujoco.MjModel, g: int):
    t = model.geom_type[g]
    size = model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return fcl.Box(*(2 * size))
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return fcl.Capsule(size[0], 2 * size[1])
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return fcl.Cylinder(size[0], 2 * size[1])
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return fcl.Sphere(size[0])
    raise ValueError(f"geom type {t} has no FCL shape here")


class CollisionChecker:
    """FCL objects for one configuration's robot, the line and a set of boxes."""

    def __init__(self, boxes, params: Twin | Params | None = None, gripper: str = "front"):
        """``params``: the configuration's Twin (its full model is used; its ``gripper`` wins), or a parameter set."""
        twin = params if isinstance(params, Twin) else as_twin(params, gripper)
        p = twin.params
        self.config = twin.config
        self.model = twin.full
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.geoms = [g for g in range(m.ngeom) if m.geom_group[g] == 3 and m.geom_bodyid[g] != 0]
        self.objects = {g: fcl.CollisionObject(_fcl_geometry(m, g), fcl.Transform()) for g in self.geoms}
        self.names = {g: m.geom(g).name for g in self.geoms}
        self.attached = {g for g in self.geoms if m.body(m.geom_bodyid[g]).name == f"{self.config.attached}_gripper"}
        self.detached = {g for g in self.geoms if m.body(m.geom_bodyid[g]).name == f"{self.config.detached}_gripper"}
        r = p["geometry.line_radius"]
        line = fcl.CollisionObject(fcl.Cylinder(r, 4.0), fcl.Transform(np.eye(3), np.array([0.0, 0.0, 0.5])))
        self.obstacles = [("line", line)]
        for b in boxes:
            lo, hi = np.asarray(b.lo, float), np.asarray(b.hi, float)
            self.obstacles.append((b.name, fcl.CollisionObject(fcl.Box(*(hi - lo)), fcl.Transform(np.eye(3), (lo + hi) / 2))))
        self._req = fcl.CollisionRequest()

    def _pose(self, qpos) -> None:
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        upright_detached_gripper(m, d, self.config.gripper)
        for g in self.geoms:
            self.objects[g].setTransform(fcl.Transform(d.geom_xmat[g].reshape(3, 3).copy(), d.geom_xpos[g].copy()))

    def collisions_at(self, qpos, on_line_ends: bool = False) -> list[tuple[str, str]]:
        """(part, obstacle) pairs in collision at one configuration (full-model ``qpos``)."""
        self._pose(qpos)
        hits = []
        for name, obj in self.obstacles:
            for g in self.geoms:
                if name == "line" and (g in self.attached or (on_line_ends and g in self.detached)):
                    continue
                if fcl.collide(self.objects[g], obj, self._req, fcl.CollisionResult()):
                    hits.append((self.names[g], name))
        return hits

    def qpos_of(self, record) -> np.ndarray:
        """Full-model joint positions of every frame of a record (its own for a closed-loop record)."""
        from plir_twin.viz.replay import record_qpos

        return record_qpos(record, self.model)

    def first_collision(self, record) -> Collision | None:
        """The first frame of a record at which a robot part meets a box or the line, or None."""
        q = self.qpos_of(record)
        n = len(q)
        for k in range(n):
            ends = k < 3 or k >= n - 3 or _on_line(record.ee_path[min(k, len(record.ee_path) - 1)])
            hits = self.collisions_at(q[k], on_line_ends=ends)
            if hits:
                part, obstacle = hits[0]
                return Collision(float(record.time_s[k] - record.time_s[0]), part, obstacle)
        return None

    def clearance_at(self, qpos) -> np.ndarray:
        """Per box: the smallest distance (m) between the robot's collision geoms and the box at one configuration
        (full-model ``qpos``), 0 where they touch or overlap. The line is not an obstacle here."""
        self._pose(qpos)
        boxes = self.obstacles[1:]
        out = np.empty(len(boxes))
        for k, (_, obj) in enumerate(boxes):
            d = min(fcl.distance(self.objects[g], obj, fcl.DistanceRequest(), fcl.DistanceResult()) for g in self.geoms)
            out[k] = max(d, 0.0)  # FCL says -1 for an overlap: no clearance
        return out

    def clearances(self, record) -> np.ndarray:
        """(frames, boxes): :meth:`clearance_at` at every frame of a record (its own ``qpos`` for a closed-loop one)."""
        q = self.qpos_of(record)
        return np.array([self.clearance_at(qk) for qk in q]).reshape(len(q), len(self.obstacles) - 1)


def _on_line(point, tol: float = 0.05) -> bool:
    """The detached gripper's centre within 5 cm of the line (its jaws' half-length): it is letting go of
    the line or taking hold of it, which the dissertation does not model (Section 3.2), not a collision."""
    return math.hypot(point[0], point[1]) < tol
