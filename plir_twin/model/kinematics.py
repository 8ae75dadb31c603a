"""Forward kinematics with the passive line rotation, the Jacobian, and damped least squares IK.

All positions are in the line frame of the attached gripper (metres); angles in radians.
``theta`` is the full vector ``[theta0, theta1, theta2, theta3, theta4]`` of Section 2.1;
``q`` is the actuated part ``[theta1..theta4]`` in chain order (``Kinematics.joints``).

theta0 is not commanded: for kinematic queries it is the static equilibrium of the passive
line hinge, the torque balance of eq. 2.1 computed on the MuJoCo model. With negligible
line friction (Section 2.1.1) the gravity torque about the line (the z axis) vanishes
when the robot's centre of mass lies in the vertical plane through the line, below it.
MuJoCo gives the centre of mass of the whole robot (``subtree_com`` of the attached
gripper) at theta0 = 0, and the equilibrium is the rotation about z that brings it under
the line: ``theta0 = atan2(y_c, -x_c)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from plir_twin.exceptions import ReachabilityError
from plir_twin.model.mjcf import home_angles
from plir_twin.model.twin import Twin
from plir_twin.params import Params

#: A target further than this on any axis (m, line frame) is refused before iterating: the robot reaches at most
#: arm + core + arm, 3 m within the geometry's bounds (plir_twin.scenario's waypoint bound).
MAX_TARGET_M = 10.0

#: DLS settings of the dissertation (Section 5.1.2.1): damping, iterations, tolerance (m).
DLS_DAMPING = 0.1
DLS_MAX_ITERATIONS = 100
DLS_TOLERANCE_M = 1e-3

#: Waypoints the dissertation uses (Sections 2.3.3, 4.1, 6.1, 6.2, 5.1.2.6): all reachable below the line.
DISSERTATION_WAYPOINTS = (
    (0.0, 0.0, 0.15), (0.0, 0.1, 0.4), (0.0, 0.0, 0.6), (0.0, 0.05, 0.25), (0.0, 0.0, 0.2),
    (0.0, 0.1, 0.6), (0.0, 0.0, 0.8), (0.0, 0.08, 0.23), (0.0, 0.08, 0.55), (-0.1, 0.1, 0.4),
    (-0.27, 0.0, 0.5), (0.0, 0.0, 0.87),
)

PART_NAMES = ("attached_gripper", "theta1", "theta2", "theta3", "theta4", "detached_gripper")


@dataclass
class IKResult:
    """Result of :meth:`Kinematics.ik`."""

    target: np.ndarray  # (3,) m
    theta: np.ndarray  # (5,) rad, theta0 (equilibrium) then theta1..theta4
    position: np.ndarray  # (3,) m, reached end-effector position
    residual_m: float
    iterations: int
    seed: int = 0  # index of the starting configuration that converged
    joints: tuple[str, ...] = field(default_factory=tuple)

    @property
    def q(self) -> np.ndarray:
        return self.theta[1:]


class Kinematics:
    """Kinematics of one configuration (``gripper`` = detached gripper) on the rigid model."""

    def __init__(self, params: "Params | Twin | None" = None, gripper: str = "front"):
        """On a :class:`~plir_twin.model.twin.Twin`'s rigid model (``params`` a Twin: its configuration), else on a new
        Twin's of ``params`` and ``gripper`` (``twin.kinematics`` is the one a Twin keeps per thread)."""
        twin = params if isinstance(params, Twin) else Twin(params, gripper)
        self.twin = twin
        self.params = twin.params
        self.config = twin.config
        self.model = twin.rigid
        self.data = mujoco.MjData(self.model)
        self.joints = self.config.joints
        m = self.model
        self._root = m.body(self.config.bodies[0]).id
        self._site = m.site(self.config.ee_site).id
        self._att_site = m.site(self.config.attached_site).id
        self._jnt = [m.joint("line_rotation").id] + [m.joint(n).id for n in self.joints]
        self._qadr = np.array([m.jnt_qposadr[j] for j in self._jnt])
        self._dadr = np.array([m.jnt_dofadr[j] for j in self._jnt])
        a = int(self._qadr[1])  # q's qpos addresses as a slice where they are consecutive (the same writes, fewer steps)
        self._qslice = slice(a, a + len(self.joints)) if np.array_equal(self._qadr[1:], np.arange(a, a + len(self.joints))) else None
        self._theta0 = math.nan  # the equilibrium theta0 the last jacobian() call left the data at
        self.lower = np.array([m.jnt_range[j][0] for j in self._jnt[1:]])
        self.upper = np.array([m.jnt_range[j][1] for j in self._jnt[1:]])
        self.home = home_angles(self.params)
        self._jac = np.zeros((3, m.nv))
        self._jacc = np.zeros((3, m.nv))

    # ------------------------------------------------------------------ basic FK
    def _set(self, theta0: float, q: np.ndarray) -> None:
        d = self.data
        d.qpos[self._qadr[0]] = theta0
        d.qpos[self._qadr[1:] if self._qslice is None else self._qslice] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def _com_at_zero(self, q: np.ndarray) -> np.ndarray:
        self._set(0.0, q)
        return self.data.subtree_com[self._root].copy()

    def line_rotation(self, q) -> float:
        """Equilibrium theta0 (rad) of the passive line hinge for actuated angles ``q`` (eq. 2.1)."""
        q = np.asarray(q, float)
        xc, yc, _ = self._com_at_zero(q)
        if xc >= 0.0:
            raise ReachabilityError(f"configuration {np.round(q, 4).tolist()} puts the centre of mass above the line: no stable line rotation")
        return math.atan2(yc, -xc)

    def full(self, q) -> np.ndarray:
        """``[theta0, q...]`` with theta0 at its equilibrium."""
        q = np.asarray(q, float)
        return np.concatenate(([self.line_rotation(q)], q))

    def forward(self, theta) -> dict[str, np.ndarray]:
        """Positions (m) of every joint and both gripper centres for the full ``theta`` (5,).

        Keys: ``attached_gripper`` (the origin), ``theta1``..``theta4`` (joint anchors),
        ``detached_gripper`` (the end effector). theta0's axis is the line (through the origin).
        """
        theta = np.asarray(theta, float)
        self._set(theta[0], theta[1:])
        d = self.data
        out = {"attached_gripper": d.site_xpos[self._att_site].copy()}
        for k, j in enumerate(self._jnt[1:], start=1):
            out[f"theta{k}"] = d.xanchor[j].copy()
        out["detached_gripper"] = d.site_xpos[self._site].copy()
        return out

    def parts(self, theta) -> np.ndarray:
        """``forward`` as a (6, 3) array in the order of :data:`PART_NAMES`."""
        f = self.forward(theta)
        return np.stack([f[k] for k in PART_NAMES])

    def end_effector(self, q) -> np.ndarray:
        """Detached gripper centre (m) for actuated ``q`` with theta0 at equilibrium."""
        q = np.asarray(q, float)
        self._set(self.line_rotation(q), q)
        return self.data.site_xpos[self._site].copy()

    # ------------------------------------------------------------------ Jacobian
    def jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position and its (3, 4) Jacobian with respect to ``q``.

        The total derivative: each column is MuJoCo's site Jacobian column (eq. 2.7) plus
        the theta0 column times d theta0 / d q_j, from the centre-of-mass Jacobian.
        """
        q = np.asarray(q, float)
        m, d = self.model, self.data
        self._set(0.0, q)
        xc, yc, _ = d.subtree_com[self._root]
        if xc >= 0.0:
            raise ReachabilityError(f"configuration {np.round(q, 4).tolist()} puts the centre of mass above the line")
        mujoco.mj_jacSubtreeCom(m, d, self._jacc, self._root)
        dx, dy = self._jacc[0, self._dadr[1:]], self._jacc[1, self._dadr[1:]]
        dtheta0 = (-xc * dy + yc * dx) / (xc * xc + yc * yc)
        self._theta0 = math.atan2(yc, -xc)  # line_rotation(q): the same numbers
        self._set(self._theta0, q)
        mujoco.mj_jacSite(m, d, self._jac, None, self._site)
        J = self._jac[:, self._dadr[1:]] + np.outer(self._jac[:, self._dadr[0]], dtheta0)
        return d.site_xpos[self._site].copy(), J

    # ------------------------------------------------------------------ IK
    def _below_line(self, theta: np.ndarray) -> bool:
        """Whether the core and both arms' joints are below the line at the full ``theta``."""
        f = self.forward(theta)
        return all(f[k][0] < 0.0 for k in ("theta2", "theta3", "theta4"))

    def _posed_below_line(self) -> bool:
        """:meth:`_below_line` of the configuration the data holds (after :meth:`jacobian`: ``[theta0, q]`` posed)."""
        anchor = self.data.xanchor
        return all(anchor[j][0] < 0.0 for j in self._jnt[2:5])

    def _seeds(self, start: np.ndarray | None) -> list[np.ndarray]:
        seeds = [] if start is None else [np.clip(np.asarray(start, float), self.lower, self.upper)]
        seeds.append(self.home)
        # stretched along the line, and swung out sideways: reach the workspace's far corners
        seeds.append(np.array([0.9, -0.9, 0.0, -1.2]))
        seeds.append(np.array([0.4, -0.4, -0.6, -0.8]))
        return seeds

    def ik(
        self,
        target,
        start=None,
        damping: float = DLS_DAMPING,
        max_iterations: int = DLS_MAX_ITERATIONS,
        tolerance_m: float = DLS_TOLERANCE_M,
    ) -> IKResult:
        """Damped least squares IK (eq. 2.8) for the detached gripper centre.

        Iterates ``dq = (J^T J + gamma^2 I)^-1 J^T e`` from ``start`` (default: home), with
        the operational joint limits enforced by clamping after each step, until
        ``|e| < tolerance_m`` or ``max_iterations``. If that start fails, fixed fallback
        starts are tried in turn. A solution must keep the core below the line.

        Raises :class:`ReachabilityError` naming the target and the smallest error left.
        """
        t = np.asarray(target, float).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ReachabilityError(f"target {t.tolist()} is not finite", target=t)
        if float(np.max(np.abs(t))) > MAX_TARGET_M:  # nothing to iterate towards (and 1e308 overflows the error's norm)
            raise ReachabilityError(f"target {t.tolist()} m is more than {MAX_TARGET_M:g} m from the attached gripper on an axis: out of "
                                    "the robot's reach (arm + core + arm is at most 3 m)", target=t)
        best = (math.inf, None)
        eye = np.eye(4) * damping**2
        for seed_index, q0 in enumerate(self._seeds(start)):
            q = q0.copy()
            for it in range(max_iterations + 1):
                try:
                    s, J = self.jacobian(q)
                except ReachabilityError:
                    break
                e = t - s
                err = float(np.linalg.norm(e))
                if err < best[0]:
                    best = (err, q)
                if err < tolerance_m:
                    # jacobian(q) left the data posed at full(q), the same theta0: no second pose of it
                    theta = np.concatenate(([self._theta0], q))
                    if self._posed_below_line():
                        return IKResult(t, theta, s, err, it, seed_index, self.joints)
                    break
                if it == max_iterations:
                    break
                dq = np.linalg.solve(J.T @ J + eye, J.T @ e)
                q = np.clip(q + dq, self.lower, self.upper)
        raise ReachabilityError(
            f"target ({t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g}) m is not reachable below the line "
            f"({self.config.detached} gripper): smallest error left {best[0] * 1000:.1f} mm after {max_iterations} DLS iterations",
            target=t,
            residual_m=best[0],
        )

    # ------------------------------------------------------------------ statics
    def static_torque(self, q) -> np.ndarray:
        """Gravity torque (N m) each actuated joint must hold at ``q``, theta0 at equilibrium.

        MuJoCo's inverse dynamics with zero velocity and acceleration (``mj_inverse``).
        """
        m, d = self.model, self.data
        theta = self.full(q)
        d.qpos[self._qadr] = theta
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        return d.qfrc_inverse[self._dadr[1:]].copy()

    def line_torque(self, theta) -> float:
        """Gravity torque (N m) about the line at the full ``theta``; zero at equilibrium."""
        m, d = self.model, self.data
        d.qpos[self._qadr] = np.asarray(theta, float)
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        return float(d.qfrc_inverse[self._dadr[0]])
