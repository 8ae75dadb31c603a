"""Clearance: how far the robot stays from the obstacles and the line along a path (Section 3.2.2, the real shape).

The smallest signed distance (m, negative for penetration) over every configuration of a record between the robot's
collision geoms and every box and the line, the grip zone excepted, measured with ``mujoco.mj_geomDistance``; the
boxes and the line are kept apart (``[avoidance] clearance`` is asked of the boxes). :class:`Clearance`,
:class:`PathClearance`, :class:`ClearanceChecker`, :func:`clearance`, :func:`checker_for` and
:func:`manoeuvre_clearance` are what the optimisers' constraint builds on. The grip zone, each piece and why
``mj_geomDistance``: docs/planning.md#clearance-planclearancepy.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from plir_twin.model.twin import Twin, Variant, as_twin
from plir_twin.params import Params
from plir_twin.plan.geometry import _axis_angle, _matmul, _quat_mat, _rot, segment_box_distance

GRIP_ZONE_M = 0.05  # the detached gripper's centre this close to the line: taking hold of it or letting go
END_FRAMES = 3  # the first and last frames of a path, where the detached gripper is on the line
LINE_HALF_LENGTH_M = 2.0  # the line as the collision checks model it: 4 m long, centred 0.5 m along z
LINE_CENTRE_Z_M = 0.5
FAR_M = 10.0  # beyond any distance in the workspace (the distance query's cap)
#: what the separating-axis bounds give away (m): far more than the distance query's own error (its convex solver's
#: tolerance is 1e-6 m), so a pair they skip is never one the query would have measured closer
BOUND_MARGIN_M = 1e-4
#: what :meth:`ClearanceChecker.paths`' bounds give away for being computed at :meth:`ClearanceChecker.fast_poses` (m):
#: far more than their round-off (about 1e-15 m) against ``mj_kinematics``' frames
FAST_POSE_MARGIN_M = 1e-9


@dataclass(frozen=True)
class Clearance:
    """The minimum signed distance along one path (m; negative: penetration), when and where; all None when there
    is no obstacle to measure against."""

    distance_m: float | None
    time_s: float | None = None
    part: str | None = None
    obstacle: str | None = None

    def as_dict(self) -> dict:
        return {"distance_m": self.distance_m, "time_s": self.time_s, "part": self.part, "obstacle": self.obstacle}

    def shortfall(self, required_m: float) -> float:
        """How far (m) the path comes closer than ``required_m``; 0 when it keeps it (or there is nothing to hit)."""
        return 0.0 if self.distance_m is None else max(0.0, float(required_m) - self.distance_m)

    def shifted(self, dt: float) -> "Clearance":
        """The same minimum on a clock ``dt`` later."""
        return self if self.time_s is None else Clearance(self.distance_m, self.time_s + dt, self.part, self.obstacle)

    def describe(self) -> str:
        if self.distance_m is None:
            return "no obstacle"
        return f"{self.distance_m * 1000:.1f} mm ({self.part} to {self.obstacle} at {self.time_s:.2f} s)"


def record_qpos(model: mujoco.MjModel, record) -> np.ndarray:
    """Full-model joint positions of every frame of a record (:func:`plir_twin.viz.replay.record_qpos`)."""
    from plir_twin.viz.replay import record_qpos as qpos

    return qpos(record, model)


def grip_zone(record) -> np.ndarray:
    """Frames where the detached gripper's parts are not measured against the line (see the module docstring)."""
    n = len(record.time_s)
    ee = np.asarray(record.ee_path)
    idx = np.minimum(np.arange(n), len(ee) - 1)
    near = np.hypot(ee[idx, 0], ee[idx, 1]) < GRIP_ZONE_M
    ends = (np.arange(n) < END_FRAMES) | (np.arange(n) >= n - END_FRAMES)
    return near | ends


class ClearanceChecker:
    """The robot of one configuration with a set of boxes and the line, for distance queries."""

    def __init__(self, boxes, params: Twin | Params | None = None, gripper: str = "front"):
        """``params``: the configuration's Twin (its ``gripper`` wins), or a parameter set with ``gripper``."""
        twin = params if isinstance(params, Twin) else as_twin(params, gripper)
        p = twin.params
        self.config = twin.config
        spec = twin.spec(Variant(scene=False))
        r = p["geometry.line_radius"]
        z0, z1 = LINE_CENTRE_Z_M - LINE_HALF_LENGTH_M, LINE_CENTRE_Z_M + LINE_HALF_LENGTH_M
        spec.worldbody.add_geom(name="clearance:line", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, 0, 0],
                                fromto=[0, 0, z0, 0, 0, z1], contype=0, conaffinity=0, group=4)
        self._set_boxes(boxes)
        for k, (_, lo, hi) in enumerate(self.boxes):
            spec.worldbody.add_geom(name=f"clearance:box{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=((lo + hi) / 2).tolist(),
                                    size=((hi - lo) / 2).tolist(), contype=0, conaffinity=0, group=4)
        self.model = m = spec.compile()
        self.data = mujoco.MjData(m)
        self.line_radius = r
        self.geoms = np.array([g for g in range(m.ngeom) if m.geom_group[g] == 3 and m.geom_bodyid[g] != 0])
        self.names = [m.geom(g).name for g in self.geoms]
        body = lambda side: m.body(f"{side}_gripper").id  # noqa: E731
        self.attached = np.array([m.geom_bodyid[g] == body(self.config.attached) for g in self.geoms])
        self.detached = np.array([m.geom_bodyid[g] == body(self.config.detached) for g in self.geoms])
        self._detached_body = body(self.config.detached)
        self._local_R = np.array([_quat_mat(m.geom_quat[g]) for g in self.geoms[self.detached]])
        self._local_p = m.geom_pos[self.geoms[self.detached]].copy()
        self.obstacle_geoms = [m.geom("clearance:line").id] + [m.geom(f"clearance:box{k}").id for k in range(len(self.boxes))]
        self._fromto = np.zeros(6)
        self._rbound = m.geom_rbound[self.geoms].copy()
        size, kind, T = m.geom_size[self.geoms], m.geom_type[self.geoms], mujoco.mjtGeom
        self._is_box = kind == T.mjGEOM_BOX
        self._is_capsule = kind == T.mjGEOM_CAPSULE
        cyl, cap, sph = kind == T.mjGEOM_CYLINDER, kind == T.mjGEOM_CAPSULE, kind == T.mjGEOM_SPHERE
        col = lambda v: v[:, None]  # noqa: E731  (G, 1): against (M, D)
        self._shape = (np.where(self._is_box[:, None], size, 0.0), col(np.where(cyl | cap, size[:, 1], 0.0)),  # box half-sizes, half-lengths
                       col(np.where(cap | sph, size[:, 0], 0.0)), col(np.where(cyl, size[:, 0], 0.0)),  # radii: round ends, cylinders
                       col(~(self._is_box | cyl | cap | sph)))
        self._rbound = col(self._rbound)

    def _set_boxes(self, boxes) -> None:
        """What the checker keeps of its boxes: (name, lo, hi), the obstacles' names and, per obstacle (the line first,
        its row unused), the boxes' centres and half-sizes."""
        self.boxes = [(b.name, np.asarray(b.lo, float), np.asarray(b.hi, float)) for b in boxes]
        self.obstacle_names = ["line"] + [name for name, _, _ in self.boxes]
        self._box_centre = np.array([np.zeros(3)] + [(lo + hi) / 2 for _, lo, hi in self.boxes])
        self._box_half = np.array([np.zeros(3)] + [(hi - lo) / 2 for _, lo, hi in self.boxes])

    def with_boxes(self, boxes) -> "ClearanceChecker":
        """This checker for as many other boxes, without a compile: its compiled model copied and the box geoms moved
        and resized (the four arrays the compiler derives from a world box geom's pos and size: geom_pos, geom_size,
        geom_aabb and geom_rbound; every array of the model as a compile would give it, tested), its own ``MjData``."""
        boxes = list(boxes)
        if len(boxes) != len(self.boxes):
            raise ValueError(f"with_boxes: {len(boxes)} boxes for a checker of {len(self.boxes)}")
        new = copy.copy(self)
        new._set_boxes(boxes)
        new.model = m = copy.copy(self.model)
        for k, (_, lo, hi) in enumerate(new.boxes):
            g, half = self.obstacle_geoms[1 + k], ((hi - lo) / 2).tolist()
            m.geom_pos[g], m.geom_size[g] = ((lo + hi) / 2).tolist(), half
            m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
            m.geom_rbound[g] = math.sqrt(half[0] * half[0] + half[1] * half[1] + half[2] * half[2])
        new.data, new._fromto = mujoco.MjData(m), np.zeros(6)
        return new

    # ------------------------------------------------------------------ poses
    def poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, G, 3) and rotation matrices (N, G, 3, 3) of the robot's collision geoms at each
        configuration (rows of full-model ``qpos``), the detached gripper turned upright as
        :func:`plir_twin.model.mjcf.upright_detached_gripper` turns it."""
        m, d = self.model, self.data
        qpos = np.atleast_2d(qpos)
        n = len(qpos)
        # the whole geom arrays are copied per configuration and the geoms picked once after the loop (the same numbers)
        gpos, gmat = np.empty((n, m.ngeom, 3)), np.empty((n, m.ngeom, 9))
        bpos, bmat = np.empty((n, 3)), np.empty((n, 9))
        b = self._detached_body
        dq, d_gpos, d_gmat, d_bpos, d_bmat = d.qpos, d.geom_xpos, d.geom_xmat, d.xpos[b], d.xmat[b]  # views into the data
        kinematics = mujoco.mj_kinematics
        for k in range(n):
            dq[:] = qpos[k]
            kinematics(m, d)
            gpos[k] = d_gpos
            gmat[k] = d_gmat
            bpos[k] = d_bpos
            bmat[k] = d_bmat
        return self._upright(gpos[:, self.geoms], gmat[:, self.geoms].reshape(n, -1, 3, 3), bpos, bmat.reshape(n, 3, 3))

    def _upright(self, pos: np.ndarray, mat: np.ndarray, bpos: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The geoms' poses (N, G, 3), (N, G, 3, 3) with the detached gripper's turned upright about its body's y axis
        (its body at ``bpos`` (N, 3), ``R`` (N, 3, 3)), in place."""
        n = len(pos)
        phi = np.arctan2(-R[:, 0, 2], R[:, 0, 0])
        c, s = np.cos(phi), np.sin(phi)
        Ry = np.zeros((n, 3, 3))
        Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = c, s, 1.0, -s, c
        Rn = (R @ Ry)[:, None]  # (n, 1, 3, 3) against each detached geom's local frame: stacked 3 x 3 products
        pos[:, self.detached] = bpos[:, None, :] + (Rn @ self._local_p[None, :, :, None])[..., 0]
        mat[:, self.detached] = Rn @ self._local_R[None]
        return pos, mat

    def fast_poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`poses` over arrays, without ``mj_kinematics``: the same frames to round-off (about 1e-15 m; MuJoCo
        composes quaternions, this rotation matrices, as (3, N) and (3, 3, N) arrays), for bounds only (:meth:`paths`
        measures every distance at :meth:`poses`' frames). Hinge joints only (the robot's): ValueError otherwise; a
        joint at its reference angle in every frame (a backlash hinge of an ID-model record) turns nothing."""
        m = self.model
        qpos = np.atleast_2d(np.asarray(qpos, float))
        n = len(qpos)
        xpos, xmat = [np.zeros((3, n))], [np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))]
        for b in range(1, m.nbody):
            p = m.body_parentid[b]
            pos = xpos[p] + _rot(xmat[p], m.body_pos[b])
            R = xmat[p] if np.array_equal(m.body_quat[b], [1, 0, 0, 0]) else _matmul(xmat[p], _quat_mat(m.body_quat[b])[:, :, None])
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                    raise ValueError(f"joint {m.joint(j).name}: fast_poses supports hinges only")
                angle = qpos[:, m.jnt_qposadr[j]] - m.qpos0[m.jnt_qposadr[j]]
                if not angle.any():
                    continue
                anchor = pos + _rot(R, m.jnt_pos[j])
                R = _matmul(R, _axis_angle(m.jnt_axis[j], angle))
                pos = anchor - _rot(R, m.jnt_pos[j])
            xpos.append(pos)
            xmat.append(R)
        b = self._detached_body
        R = xmat[b]
        phi = np.arctan2(-R[0, 2], R[0, 0])  # the detached gripper turned upright, as _upright turns it
        c, s, zero = np.cos(phi), np.sin(phi), np.zeros(n)
        Rn = _matmul(R, np.array([[c, zero, s], [zero, zero + 1.0, zero], [-s, zero, c]]))
        pos, mat = np.empty((len(self.geoms), 3, n)), np.empty((len(self.geoms), 3, 3, n))  # transposed once at the end
        for i, g in enumerate(self.geoms):
            body = b if self.detached[i] else m.geom_bodyid[g]
            Rb = Rn if self.detached[i] else xmat[body]
            pos[i] = xpos[body] + _rot(Rb, m.geom_pos[g])
            mat[i] = _matmul(Rb, _quat_mat(m.geom_quat[g])[:, :, None])
        return np.ascontiguousarray(pos.transpose(2, 0, 1)), np.ascontiguousarray(mat.transpose(3, 0, 1, 2))

    def lower_bounds(self, pos: np.ndarray) -> np.ndarray:
        """(N, G, 1 + boxes) lower bounds of the distances: each geom's bounding sphere against the line's axis
        and each box."""
        rb = self.model.geom_rbound[self.geoms]
        out = np.empty(pos.shape[:2] + (1 + len(self.boxes),))
        out[..., 0] = np.hypot(pos[..., 0], pos[..., 1]) - self.line_radius - rb
        for k, (_, lo, hi) in enumerate(self.boxes):
            out[..., 1 + k] = np.linalg.norm(np.maximum(0.0, np.maximum(lo - pos, pos - hi)), axis=-1) - rb
        return out

    def _support(self, a: np.ndarray, g: np.ndarray) -> np.ndarray:
        """(M, D): the support (the half-width of the projection) of robot geoms ``g`` (M,) along D unit directions,
        from ``a`` (M, D, 3): |direction . the geom's local axis i|. Boxes, capsules, cylinders and spheres by their
        sizes; any other type by its bounding sphere."""
        hbox, hl, rcap, rcyl, other = (v[g] for v in self._shape)
        a2 = a[..., 2]
        out = (a * hbox[:, None, :]).sum(axis=-1) + a2 * hl + rcap + rcyl * np.sqrt(np.maximum(0.0, 1.0 - a2 * a2))
        return np.where(other, self._rbound[g], np.minimum(out, self._rbound[g]))

    def tight_bounds(self, pos: np.ndarray, mat: np.ndarray, g: np.ndarray, o: np.ndarray, lb: np.ndarray) -> np.ndarray:
        """Lower bounds at least as tight as :meth:`lower_bounds`' ``lb`` (M,) of M pairs: robot geom ``g`` at
        (``pos`` (M, 3), ``mat`` (M, 3, 3)) against obstacle ``o``. Separating-axis gaps less :data:`BOUND_MARGIN_M`
        (a convex shape's distance from another is at least their gap along any axis). Against the line: along the
        direction from the line's axis to the geom's centre. Against a box: the geom's axis-aligned box against it (the
        Euclidean length of their separation) and, for a box geom, along its own axes; for a capsule, its exact distance
        (:func:`segment_box_distance`: ``mj_geomDistance``'s to 1e-9 m, tested). Used only where it says the
        shapes are apart: in contact the distance query's depth (a primitive collider's deepest contact) may exceed
        the least translation that separates them, which the gaps bound."""
        raw = np.empty(len(o))
        on_line = o == 0
        for sel, bound in ((on_line, self._line_gaps), (~on_line, self._box_gaps)):
            if sel.any():
                raw[sel] = bound(pos[sel], mat[sel], g[sel], o[sel])
        tight = raw - BOUND_MARGIN_M
        return np.where((tight > 0.0) & (tight > lb), tight, lb)

    def _line_gaps(self, pos, mat, g, o) -> np.ndarray:
        """Gaps from the line along the direction from its axis to each geom's centre (-inf on the axis)."""
        rho = np.hypot(pos[:, 0], pos[:, 1])
        r = np.where(rho > 1e-9, rho, 1.0)
        radial = np.abs((pos[:, 0] / r)[:, None] * mat[:, 0, :] + (pos[:, 1] / r)[:, None] * mat[:, 1, :])
        return np.where(rho > 1e-9, rho - self.line_radius - self._support(radial[:, None, :], g)[:, 0], -np.inf)

    def _box_gaps(self, pos, mat, g, o) -> np.ndarray:
        """Gaps from boxes ``o``: each geom's axis-aligned box against the box, a box geom's own axes, a capsule's exact distance."""
        A = np.abs(mat)  # A[m, j, i] = |world axis j . local axis i|
        c, e = self._box_centre[o], self._box_half[o]
        d = pos - c
        gap = np.abs(d) - e - self._support(A, g)
        box = np.where(np.any(gap > 0, axis=-1), np.sqrt((np.maximum(gap, 0.0) ** 2).sum(axis=-1)), gap.max(axis=-1))
        own = np.abs((d[:, None, :] @ mat)[:, 0, :]) - self._shape[0][g] - (e[:, None, :] @ A)[:, 0, :]
        box = np.where(self._is_box[g], np.maximum(box, own.max(axis=-1)), box)
        cap = self._is_capsule[g]  # a capsule: its exact distance
        hl, axis = self._shape[1][g[cap]], mat[cap][:, :, 2]
        box[cap] = np.maximum(box[cap], segment_box_distance(pos[cap] - hl * axis, pos[cap] + hl * axis, c[cap], e[cap]) - self._shape[2][g[cap], 0])
        return box

    def _distance(self, pos, mat, g: int, o: int, cap: float) -> float:
        """Signed distance of robot geom index ``g`` at pose (pos, mat) to obstacle index ``o`` (capped at ``cap``)."""
        gid = self.geoms[g]
        self.data.geom_xpos[gid] = pos
        self.data.geom_xmat[gid] = mat.ravel()
        return mujoco.mj_geomDistance(self.model, self.data, int(gid), int(self.obstacle_geoms[o]), cap, self._fromto)

    def _mask(self, n: int, zone: np.ndarray) -> np.ndarray:
        """(N, G, 1 + boxes): which pairs are measured (the grip zone excepted)."""
        use = np.ones((n, len(self.geoms), 1 + len(self.boxes)), bool)
        use[:, self.attached, 0] = False
        use[np.ix_(zone, np.flatnonzero(self.detached), [0])] = False
        return use

    # ------------------------------------------------------------------ queries
    def distances_at(self, qpos, on_line_ends: bool = False) -> dict[tuple[str, str], float]:
        """Signed distance of every (part, obstacle) pair at one configuration (the grip zone's pairs left out)."""
        pos, mat = self.poses(qpos)
        use = self._mask(1, np.array([on_line_ends]))[0]
        self.data.qpos[:] = np.atleast_2d(qpos)[0]
        mujoco.mj_kinematics(self.model, self.data)
        return {(self.names[g], self.obstacle_names[o]): self._distance(pos[0, g], mat[0, g], g, o, FAR_M)
                for g in range(len(self.geoms)) for o in range(len(self.obstacle_geoms)) if use[g, o]}

    def closest_points(self, qpos, obstacle: str | None = None, on_line_ends: bool = False):
        """The nearest pair of the robot's parts and the boxes at one configuration (``obstacle``: that box only; None:
        any box): ``(distance_m, part, obstacle, point on the part (3,), point on the obstacle (3,))`` in the line frame,
        the points mj_geomDistance's ``fromto``; None without boxes. For drawing the closest approach."""
        pos, mat = self.poses(qpos)
        use = self._mask(1, np.array([on_line_ends]))[0]
        self.data.qpos[:] = np.atleast_2d(qpos)[0]
        mujoco.mj_kinematics(self.model, self.data)
        best = None
        for o in range(1, len(self.obstacle_geoms)):
            if obstacle is not None and self.obstacle_names[o] != obstacle:
                continue
            for g in np.flatnonzero(use[:, o]):
                d = self._distance(pos[0, g], mat[0, g], int(g), o, FAR_M)
                if best is None or d < best[0]:
                    best = (float(d), self.names[g], self.obstacle_names[o], self._fromto[:3].copy(), self._fromto[3:].copy())
        return best

    def path(self, record, poses: tuple[np.ndarray, np.ndarray] | None = None, stop_below: float | None = None) -> "PathClearance":
        """The exact minimum signed distances along a record (see the module docstring): to the boxes (None when
        there is none) and, separately, to the line. ``poses``: :meth:`poses` of the record's frames where the caller
        keeps them (they depend on the robot alone, not on the boxes). ``stop_below`` (m): a search that finds a box
        distance below it (a line distance below 0) stops there and returns that distance, not necessarily the least:
        enough to refuse the path, as a search for the least would (the result is the exact minimum otherwise)."""
        q = record_qpos(self.model, record)
        pos, mat = self.poses(q) if poses is None else poses  # read, never written
        lb = self.lower_bounds(pos)
        lb[~self._mask(len(q), grip_zone(record))] = np.inf
        self.data.qpos[:] = q[0]
        mujoco.mj_kinematics(self.model, self.data)  # the obstacles' poses (static)
        t = np.asarray(record.time_s)
        boxes, line = lb.copy(), lb
        boxes[..., 0] = np.inf
        line[..., 1:] = np.inf
        stop = (-math.inf, -math.inf) if stop_below is None else (float(stop_below), 0.0)
        return PathClearance(self._minimum(boxes, pos, mat, t, stop[0]) if self.boxes else Clearance(None), self._minimum(line, pos, mat, t, stop[1]))

    def _minimum(self, lb: np.ndarray, pos, mat, t, stop: float = -math.inf) -> Clearance:
        """The smallest distance of the pairs whose lower bound is finite, measuring nearest bound first and
        stopping where the bound exceeds the best distance found. A pair whose :meth:`tight_bounds` is not below the
        best distance found so far is passed over: it could not have become the best, so the pairs measured, their
        order, their caps and the result are the same as without that test, with fewer distance queries."""
        order = np.argsort(lb, axis=None)
        bounds = lb.ravel()[order]
        n_g, n_o = lb.shape[1], lb.shape[2]
        unravel = lambda idx: (idx // (n_g * n_o), (idx // n_o) % n_g, idx % n_o)  # noqa: E731
        if not bounds[0] < math.inf:  # nothing to measure (a masked pair is never measured)
            return Clearance(None)
        k, g, o = unravel(int(order[0]))
        first = self._distance(pos[k, g], mat[k, g], g, o, FAR_M)
        best, where = (first, (k, g, o)) if first < math.inf else (math.inf, None)
        if best < stop:
            return Clearance(float(best), float(t[k] - t[0]), self.names[g], self.obstacle_names[o])
        # only the pairs whose bound lies below the first distance can be measured after it
        n = int(np.searchsorted(bounds, best, side="left"))
        rest = order[1:max(n, 1)]
        ks, gs, os_ = unravel(rest)
        tight = self.tight_bounds(pos[ks, gs], mat[ks, gs], gs, os_, bounds[1:max(n, 1)])
        # a pair whose tight bound is not below the first distance is passed over whatever the loop finds (the best only
        # falls): dropped here at once, the loop visits the others in the same order and stops where it stopped
        keep = tight < best
        for idx, b, b_tight in zip(rest[keep].tolist(), bounds[1:max(n, 1)][keep].tolist(), tight[keep].tolist()):
            if b >= best:
                break
            if b_tight >= best:
                continue
            k, g, o = unravel(idx)
            dist = self._distance(pos[k, g], mat[k, g], g, o, min(best, FAR_M))
            if dist < best:
                best, where = dist, (k, g, o)
                if best < stop:
                    break
        if where is None:
            return Clearance(None)
        k, g, o = where
        return Clearance(float(best), float(t[k] - t[0]), self.names[g], self.obstacle_names[o])


    # ------------------------------------------------------------------ a generation at a time
    def paths(self, records) -> list["PathClearance"]:
        """:meth:`path` of each record, the same numbers, for a whole generation of records at once: the bounds of
        every pair (:meth:`lower_bounds`, :meth:`tight_bounds`) over :meth:`fast_poses` of every frame of every record
        (less :data:`FAST_POSE_MARGIN_M`) in a few array passes, and ``mj_kinematics`` (:meth:`poses`) and
        ``mj_geomDistance`` only at the frames and pairs the bounds cannot rule out, in :meth:`_minimum`'s order
        (nearest bound first, stopping where the bound exceeds the best distance found). The minimum of each path is
        the minimum over all its pairs, as :meth:`path`'s; what is measured is measured at :meth:`poses`' frames."""
        return self.paths_windows(records, 0)[0]

    def paths_windows(self, records, windows: int, cap_m: float = math.inf) -> tuple[list["PathClearance"], np.ndarray]:
        """:meth:`paths` and, with ``windows`` >= 1, the smallest signed distance to the boxes (m) in each of ``windows``
        equal parts of each record's frames (frame k of N in part floor(windows k / N)): ``(paths, (records,
        windows))``, each part's minimum exact as :meth:`paths` measures it (its own nearest-bound-first search) and
        the path's minimum the smallest of them (the same number as :meth:`path`'s). A part is only searched for a
        distance below ``cap_m`` and reads ``inf`` (at least ``cap_m``) where it has none, unless it holds the path's
        nearest bound or no part came below ``cap_m`` (then every part is measured exactly). Spacetime's SLSQP search takes the parts as separate
        constraints (:mod:`plir_twin.optimise.spacetime`): one minimum over the whole path jumps between distant frames
        as the path moves, each part's much less. ``windows`` 0: :meth:`paths`' own searches and an empty (records, 0)
        array; the parts are ``inf`` without boxes."""
        records, windows = list(records), int(windows)
        W = np.full((len(records), windows), np.inf)
        if not records:
            return [], W
        qs = [record_qpos(self.model, r) for r in records]
        starts = np.concatenate([[0], np.cumsum([len(q) for q in qs])])
        Q = np.concatenate(qs)
        pos, mat = self.fast_poses(Q)
        lb = self.lower_bounds(pos) - FAST_POSE_MARGIN_M
        lb[~self._mask(len(Q), np.concatenate([grip_zone(r) for r in records]))] = np.inf
        self.data.qpos[:] = Q[0]
        mujoco.mj_kinematics(self.model, self.data)  # the obstacles' poses (static)
        searches, later = [], []  # (record, which, bounds (frames, G, O) of one path's pairs, first frame); the parts left unmeasured
        for c in range(len(records)):
            block = lb[starts[c]:starts[c + 1]]
            if self.boxes:
                boxes = block.copy()
                boxes[..., 0] = np.inf
                for search in self._window_searches(c, boxes, windows):
                    if search[4] == -math.inf:  # the whole path, or the part holding its nearest bound: exact
                        searches.append(search[:4])
                        continue
                    if search[4] < cap_m:  # only a distance below cap_m is measured
                        searches.append(search[:4] + (cap_m,))
                    later.append(search[:4])
            line = block.copy()
            line[..., 1:] = np.inf
            searches.append((c, "line", line, 0))
        found = self._minima(searches, starts, Q, pos, mat)
        if later:  # a record with no part below cap_m: every part measured exactly
            short = {c for c in range(len(records)) if min((found[(c, w)][0] for w in range(windows) if (c, w) in found), default=math.inf) >= cap_m}
            found |= self._minima([s for s in later if s[0] in short], starts, Q, pos, mat)
        out = []
        for c, r in enumerate(records):
            t = np.asarray(r.time_s)
            parts = [found.get((c, w)) for w in range(windows)]
            for w, hit in enumerate(parts):
                W[c, w] = np.inf if hit is None else hit[0]
            hits = [h for h in parts if h is not None]
            whole = found.get((c, "obstacles")) if windows == 0 else (min(hits, key=lambda h: h[0]) if hits else None)
            got = {"obstacles": self._clearance(whole, t), "line": self._clearance(found.get((c, "line")), t)}
            out.append(PathClearance(got["obstacles"] if self.boxes else Clearance(None), got["line"]))
        return out, W

    @staticmethod
    def _window_searches(c: int, boxes: np.ndarray, windows: int) -> list:
        """The box searches of record ``c`` (bounds (frames, G, O)): one over the whole path, or one per part (its
        frames' bounds, a view, and its first frame), each with its smallest bound (-inf for the part holding the
        path's smallest: always measured)."""
        if windows == 0:
            return [(c, "obstacles", boxes, 0, -math.inf)]
        part, per_frame = np.minimum(np.arange(len(boxes)) * windows // len(boxes), windows - 1), boxes.min(axis=(1, 2))
        nearest, e = part[int(np.argmin(per_frame))], np.searchsorted(part, np.arange(windows + 1)).tolist()
        return [(c, w, boxes[e[w]:e[w + 1]], e[w], -math.inf if w == nearest else float(per_frame[e[w]:e[w + 1]].min(initial=math.inf)))
                for w in range(windows)]

    def _clearance(self, hit, t) -> Clearance:
        if hit is None:
            return Clearance(None)
        best, (k, g, o) = hit
        return Clearance(float(best), float(t[k] - t[0]), self.names[g], self.obstacle_names[o])

    def _minima(self, searches, starts, Q, pos, mat) -> dict:
        """``{(record, which): (distance, (frame, geom, obstacle))}`` of each search of :meth:`paths` (absent: nothing
        measured; a search (record, which, bounds, first frame) with a fifth element, a cap (m): only a distance below it, looked for as if one at the cap
        had been found). Three passes over all searches: the nearest-bound pair of each measured, the tight bounds of the
        pairs whose bound lies below that distance in one call, then each search's remaining pairs in order."""
        have = np.zeros(len(Q), bool)  # frames whose exact poses (poses(), mj_kinematics) are in ex_pos, ex_mat
        ex_pos, ex_mat = np.empty_like(pos), np.empty_like(mat)

        def posed(frames):
            new = np.unique(np.asarray(frames, int))
            new = new[~have[new]]
            if len(new):
                ex_pos[new], ex_mat[new] = self.poses(Q[new])
                have[new] = True

        n_g, n_o = pos.shape[1], len(self.obstacle_geoms)
        unravel = lambda idx: (idx // (n_g * n_o), (idx // n_o) % n_g, idx % n_o)  # noqa: E731
        heads = []
        for c, which, bound, f0, *cap in (s for s in searches if s[2].size):
            order = np.argsort(bound, axis=None)
            bounds = bound.ravel()[order]
            order += f0 * n_g * n_o  # the record's frames: the search's bounds start at its frame f0
            if bounds[0] < math.inf:
                heads.append((c, which, order, bounds, cap[0] if cap else math.inf))
        firsts = [(int(starts[c]) + int(unravel(int(order[0]))[0])) for c, _, order, _, _ in heads]
        posed(firsts)
        found, tails = {}, []
        for (c, which, order, bounds, cap), f in zip(heads, firsts):
            _, g, o = unravel(int(order[0]))
            d = self._distance(ex_pos[f, g], ex_mat[f, g], g, o, FAR_M)
            if d < cap:
                found[(c, which)] = (d, unravel(int(order[0])))
            best = min(d, cap)
            n = max(int(np.searchsorted(bounds, best, side="left")), 1)
            tails.append((c, which, order[1:n], bounds[1:n], best))
        flat = np.concatenate([t[2] for t in tails] + [np.zeros(0, int)]).astype(int)
        ks, gs, os_ = unravel(flat)
        ks = ks + np.repeat([int(starts[t[0]]) for t in tails], [len(t[2]) for t in tails]).astype(int)
        sphere = np.concatenate([t[3] for t in tails] + [np.zeros(0)])
        tight = self.tight_bounds(pos[ks, gs], mat[ks, gs], gs, os_, sphere) if len(flat) else sphere
        keep_all = tight < np.repeat([t[4] for t in tails], [len(t[2]) for t in tails])
        posed(ks[keep_all])  # every frame a search below may measure, in one poses() call
        at = 0
        for c, which, rest, bounds, best in tails:
            tt = tight[at:at + len(rest)]
            at += len(rest)
            keep = tt < best
            if keep.any():
                self._descend(found, (c, which), int(starts[c]), rest[keep], bounds[keep], tt[keep], best, unravel, ex_pos, ex_mat)
        return found

    def _descend(self, found, key, start, rest, bounds, tight, best, unravel, ex_pos, ex_mat) -> None:
        """:meth:`_minimum`'s loop over one search's remaining pairs (nearest bound first), measured at exact poses."""
        frames = start + unravel(rest)[0]
        for idx, f, b, b_tight in zip(rest.tolist(), frames.tolist(), bounds.tolist(), tight.tolist()):
            if b >= best:
                break
            if b_tight >= best:
                continue
            _, g, o = unravel(idx)
            dist = self._distance(ex_pos[f, g], ex_mat[f, g], g, o, min(best, FAR_M))
            if dist < best:
                best = dist
                found[key] = (dist, unravel(idx))

@dataclass(frozen=True)
class PathClearance:
    """One path's clearance: to the obstacle boxes (what ``[avoidance] clearance`` asks of every optimiser) and to
    the line outside the grip zone (which must not be struck: 0 is required there)."""

    obstacles: Clearance
    line: Clearance

    def as_dict(self) -> dict:
        """``{"distance_m", "time_s", "part", "obstacle"}`` of the boxes, with the line's as ``line``."""
        line = self.line.as_dict()
        line.pop("obstacle")
        return {**self.obstacles.as_dict(), "line": line}

    def shortfall(self, required_m: float) -> float:
        """Metres short of ``required_m`` from the boxes plus metres into the line (0: clear)."""
        return self.obstacles.shortfall(required_m) + self.line.shortfall(0.0)

    def shifted(self, dt: float) -> "PathClearance":
        return PathClearance(self.obstacles.shifted(dt), self.line.shifted(dt))

    def problems(self, required_m: float, path: str) -> list[str]:
        """What this path breaks, in words (empty when clear)."""
        out = []
        c = self.obstacles
        name = f"the {path} path" if path else "the path"
        if c.distance_m is not None and c.distance_m < required_m:
            what = "collides" if c.distance_m < 0 else "comes closer than the clearance"
            out.append(f"{name} {what}: {c.describe()}, {required_m * 1000:.0f} mm required")
        if self.line.distance_m is not None and self.line.distance_m < 0:
            out.append(f"{name} strikes the line: {self.line.describe()}")
        return out


def checker_for(scenario, params: Twin | Params | None = None) -> ClearanceChecker:
    """The checker of a scenario's boxes in its gripper's frame: kept by the Twin (one per set of boxes and thread,
    since it owns an ``MjData``; the most recently used kept) when ``params`` is the scenario's Twin; a new one for a
    parameter set."""
    twin = as_twin(params, scenario.gripper)
    boxes = tuple(scenario.obstacles)

    def make() -> ClearanceChecker:  # the first checker of as many boxes is compiled, the others copied from it
        seen, first = twin.local(("clearance", len(boxes)), lambda: (boxes, ClearanceChecker(boxes, twin)))
        return first if seen == boxes else first.with_boxes(boxes)

    return twin.local_lru(("clearance", boxes), make)


def clearance(record, where, params: Twin | Params | None = None) -> PathClearance:
    """The clearance of a record's path from a scenario's boxes and from the line (``where``: a scenario, or a
    :class:`ClearanceChecker`)."""
    checker = where if isinstance(where, ClearanceChecker) else checker_for(where, params)
    return checker.path(record)


def manoeuvre_clearance(where, commanded, simulated=None, params: Twin | Params | None = None) -> dict:
    """The JSON ``clearance`` of a manoeuvre: ``commanded`` (its ID-model record) and, for the closed loop,
    ``simulated``; the commanded path's time is put on the simulated record's clock (lead-in hold included)."""
    checker = where if isinstance(where, ClearanceChecker) else checker_for(where, params)
    out = {}
    shift = simulated.trajectory_start_s - commanded.trajectory_start_s if simulated is not None else 0.0
    out["commanded"] = checker.path(commanded).shifted(shift).as_dict()
    if simulated is not None:
        out["simulated"] = checker.path(simulated).as_dict()
    return out
