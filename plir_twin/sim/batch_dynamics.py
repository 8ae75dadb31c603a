"""The ID model over arrays: every sample of every candidate of a generation in one call (issue 28, item 2).

:class:`BatchID` computes what :meth:`plir_twin.sim.dynamics.IDModel.inverse` computes with ``mj_inverse`` (Section
2.2.1; theta0 at its equilibrium, eq. 2.1; torques in N m) as a recursive Newton-Euler pass compiled with numba, one
sample at a time over all samples of all candidates in one call, read from the same compiled ``MjModel``; it agrees
with ``mj_inverse`` to round-off. :meth:`BatchID.evaluate` is :meth:`IDModel.evaluate` (limits of eqs. 2.19-2.31,
charges of eqs. 2.33/4.3) for a list of splines: the splines sampled in one compiled call
(:func:`plir_twin.trajectory.batch_spline.sample_many`), the torques, the limits per sample and their maxima per
candidate in two more. What is supported and the fallback: docs/trajectories.md#the-id-model-over-arrays-simbatch_dynamicspy.
"""

from __future__ import annotations

import math

import mujoco
import numba
import numpy as np

from plir_twin import budget
from plir_twin.sim.dynamics import LIMITS, SPEED_RATIO_ABOVE_STALL, IDModel, Limits, penalised_charge
from plir_twin.trajectory.batch_spline import CACHE, sample_many


class UnsupportedModel(ValueError):
    """The model has a joint type or a tree this pass does not cover."""


def _quat_mat(quat) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out.reshape(3, 3)


# ---------------------------------------------------------------- compiled kernels (one sample at a time, all samples in one call)
# The helpers take (array, row) pairs, never a slice: a view costs more than the few products it feeds.
@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _mv(M, mi, V, vi, Out, oi):
    """Out[oi] = M[mi] V[vi]: a 3x3 matrix of the stack ``M`` (n, 3, 3) times a row of ``V`` (n, 3)."""
    for i in range(3):
        Out[oi, i] = M[mi, i, 0] * V[vi, 0] + M[mi, i, 1] * V[vi, 1] + M[mi, i, 2] * V[vi, 2]


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _mm(A, ai, B, bi, Out, oi):
    """Out[oi] = A[ai] B[bi] of stacks of 3x3 matrices."""
    for i in range(3):
        for k in range(3):
            Out[oi, i, k] = A[ai, i, 0] * B[bi, 0, k] + A[ai, i, 1] * B[bi, 1, k] + A[ai, i, 2] * B[bi, 2, k]


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _cross_add(A, ai, B, bi, Out, oi):
    """Out[oi] += A[ai] x B[bi] of rows of (n, 3) stacks."""
    x = A[ai, 1] * B[bi, 2] - A[ai, 2] * B[bi, 1]
    y = A[ai, 2] * B[bi, 0] - A[ai, 0] * B[bi, 2]
    z = A[ai, 0] * B[bi, 1] - A[ai, 1] * B[bi, 0]
    Out[oi, 0] += x
    Out[oi, 1] += y
    Out[oi, 2] += z


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _inertia_times(R, b, inertia, V, vi, T, ti, Out, oi):
    """Out[oi] = R[b] diag(inertia[b]) R[b]^T V[vi]: body b's inertia about its centre of mass (principal axes R[b])
    times a vector; T[ti] is work."""
    for k in range(3):
        T[ti, k] = inertia[b, k] * (R[b, 0, k] * V[vi, 0] + R[b, 1, k] * V[vi, 1] + R[b, 2, k] * V[vi, 2])
    _mv(R, b, T, ti, Out, oi)


@numba.njit(cache=CACHE, error_model="numpy")
def _kinematics(parent, jnt, body_pos, body_R, jnt_pos, jnt_axis, K, K2, qpos0, body_ipos, inertia_R, qpos,
                xpos, xmat, anchor, axis, xipos, ximat, TV, TM):
    """Body frames at joint angles ``qpos`` (njnt,), as ``mj_kinematics`` computes them: ``xpos``, ``xmat``,
    ``anchor`` (the joint's anchor; the body origin where it has none), ``axis`` (the joint's world axis), ``xipos``,
    ``ximat``; TV (4, 3) and TM (2, 3, 3) are work."""
    for i in range(3):
        xpos[0, i] = anchor[0, i] = 0.0
        for k in range(3):
            xmat[0, i, k] = 1.0 if i == k else 0.0
    for b in range(1, parent.shape[0]):
        p, j = parent[b], jnt[b]
        _mv(xmat, p, body_pos, b, TV, 0)
        for i in range(3):
            xpos[b, i] = xpos[p, i] + TV[0, i]
        _mm(xmat, p, body_R, b, TM, 0)
        if j >= 0:
            _mv(TM, 0, jnt_pos, j, TV, 0)
            for i in range(3):
                anchor[b, i] = xpos[b, i] + TV[0, i]
            _mv(TM, 0, jnt_axis, j, axis, b)
            angle = qpos[j] - qpos0[j]
            s, c1 = math.sin(angle), 1.0 - math.cos(angle)
            for i in range(3):  # Rodrigues: I + K sin + K^2 (1 - cos)
                for k in range(3):
                    TM[1, i, k] = (1.0 if i == k else 0.0) + K[j, i, k] * s + K2[j, i, k] * c1
            _mm(TM, 0, TM, 1, xmat, b)
            _mv(xmat, b, jnt_pos, j, TV, 0)
            for i in range(3):
                xpos[b, i] = anchor[b, i] - TV[0, i]
        else:
            for i in range(3):
                anchor[b, i] = xpos[b, i]
                for k in range(3):
                    xmat[b, i, k] = TM[0, i, k]
        _mv(xmat, b, body_ipos, b, TV, 0)
        for i in range(3):
            xipos[b, i] = xpos[b, i] + TV[0, i]
        _mm(xmat, b, inertia_R, b, ximat, b)


@numba.njit(cache=CACHE, error_model="numpy")
def _outward(parent, jnt, anchor, axis, qvel, qacc, w, dw, acc, TV):
    """Angular velocities ``w``, accelerations ``dw`` and the linear accelerations ``acc`` at each body's anchor,
    outward from the root (no gravity: the model is gravity compensated)."""
    for i in range(3):
        w[0, i] = dw[0, i] = acc[0, i] = 0.0
    for b in range(1, parent.shape[0]):
        p, j = parent[b], jnt[b]
        for i in range(3):
            TV[0, i] = anchor[b, i] - anchor[p, i]
            acc[b, i] = acc[p, i]
            TV[1, i] = 0.0
            w[b, i], dw[b, i] = w[p, i], dw[p, i]
        _cross_add(dw, p, TV, 0, acc, b)
        _cross_add(w, p, TV, 0, TV, 1)
        _cross_add(w, p, TV, 1, acc, b)
        if j >= 0:
            for i in range(3):
                TV[1, i] = axis[b, i] * qvel[j]
                w[b, i] += TV[1, i]
                dw[b, i] += axis[b, i] * qacc[j]
            _cross_add(w, p, TV, 1, dw, b)


@numba.njit(cache=CACHE, error_model="numpy")
def _inward(parent, jnt, mass, inertia, gravcomp, gravity, armature, damping, dofadr, anchor, axis, xipos, ximat,
            qvel, qacc, w, dw, acc, force, moment, gforce, gmoment, TV, tau, grav):
    """``qfrc_inverse`` (gravity compensated: M qacc + C qvel, plus armature and damping) and ``qfrc_gravcomp`` (nv,)
    into ``tau`` and ``grav``: forces and moments about each joint's anchor inward from the leaves, projected on the
    joint's axis (Section 2.2.1's ID model)."""
    force[:, :] = 0.0
    moment[:, :] = 0.0
    gforce[:, :] = 0.0
    gmoment[:, :] = 0.0
    for b in range(parent.shape[0] - 1, 0, -1):
        for i in range(3):
            TV[0, i] = xipos[b, i] - anchor[b, i]  # c: the centre of mass from the anchor
            TV[1, i] = 0.0
            TV[2, i] = acc[b, i]
        _cross_add(w, b, TV, 0, TV, 1)
        _cross_add(dw, b, TV, 0, TV, 2)
        _cross_add(w, b, TV, 1, TV, 2)
        for i in range(3):
            TV[1, i] = mass[b] * TV[2, i]  # the body's force
            force[b, i] += TV[1, i]
        _inertia_times(ximat, b, inertia, dw, b, TV, 2, TV, 3)
        for i in range(3):
            moment[b, i] += TV[3, i]
        _inertia_times(ximat, b, inertia, w, b, TV, 2, TV, 3)
        _cross_add(w, b, TV, 3, moment, b)
        _cross_add(TV, 0, TV, 1, moment, b)
        gm = -mass[b] * gravcomp[b]
        for i in range(3):
            TV[2, i] = gm * gravity[0, i]
            gforce[b, i] += TV[2, i]
        _cross_add(TV, 0, TV, 2, gmoment, b)
        j = jnt[b]
        if j >= 0:
            d = dofadr[j]
            tau[d] = axis[b, 0] * moment[b, 0] + axis[b, 1] * moment[b, 1] + axis[b, 2] * moment[b, 2] + armature[d] * qacc[d] + damping[d] * qvel[d]
            grav[d] = axis[b, 0] * gmoment[b, 0] + axis[b, 1] * gmoment[b, 1] + axis[b, 2] * gmoment[b, 2]
        p = parent[b]
        if p > 0:
            for i in range(3):
                TV[0, i] = anchor[b, i] - anchor[p, i]
                force[p, i] += force[b, i]
                moment[p, i] += moment[b, i]
                gforce[p, i] += gforce[b, i]
                gmoment[p, i] += gmoment[b, i]
            _cross_add(TV, 0, force, b, moment, p)
            _cross_add(TV, 0, gforce, b, gmoment, p)


@numba.njit(cache=CACHE, error_model="numpy")
def _inverse_kernel(parent, jnt, body_pos, body_R, jnt_pos, jnt_axis, K, K2, qpos0, body_ipos, inertia_R, mass, inertia,
                    gravcomp, gravity, armature, damping, dofadr, site_body, site_pos, anchor_body, jnt_body0, q, qd, qdd,
                    theta0, tau_sta, tau_dyn, parts):
    """Every sample i of ``q``, ``qd``, ``qdd`` (N, 4): theta0 (eq. 2.1: the line rotation that brings the centre of
    mass, computed at theta0 = 0, under the line, atan2(y_c, -x_c)), then the Newton-Euler pass at it; rows i of
    ``theta0`` (N,), ``tau_sta``, ``tau_dyn`` (N, 4; N m) and ``parts`` (N, 6, 3; m) written. One kinematics pass
    per sample, at theta0 = 0."""
    nb, nj = parent.shape[0], qpos0.shape[0]
    msum = mass.sum()
    xpos, anchor, axis, xipos = np.empty((nb, 3)), np.empty((nb, 3)), np.zeros((nb, 3)), np.empty((nb, 3))
    xmat, ximat = np.empty((nb, 3, 3)), np.empty((nb, 3, 3))
    w, dw, acc = np.empty((nb, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    force, moment, gforce, gmoment = np.empty((nb, 3)), np.empty((nb, 3)), np.empty((nb, 3)), np.empty((nb, 3))
    TV, TM, GV = np.empty((4, 3)), np.empty((2, 3, 3)), np.empty((1, 3))
    qpos, qvel, qacc, tau, grav = np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(nj)
    root = jnt_body0  # the line rotation's body
    for i in range(q.shape[0]):
        qpos[0] = 0.0
        for j in range(1, nj):
            qpos[j], qvel[j], qacc[j] = q[i, j - 1], qd[i, j - 1], qdd[i, j - 1]
        _kinematics(parent, jnt, body_pos, body_R, jnt_pos, jnt_axis, K, K2, qpos0, body_ipos, inertia_R, qpos,
                    xpos, xmat, anchor, axis, xipos, ximat, TV, TM)
        cy, cx = 0.0, 0.0
        for b in range(1, nb):
            cx += mass[b] * xipos[b, 0]
            cy += mass[b] * xipos[b, 1]
        th = theta0[i] = math.atan2(cy / msum, -(cx / msum))
        # At theta0 the whole chain is the theta0 = 0 one turned by theta0 about the line (joint 0's axis through its
        # anchor), which does not move: the dynamic torques (no gravity in them, joint 0 at rest) are the same, the
        # static ones those of gravity turned by -theta0 (the same numbers as a second pass at theta0 to round-off).
        _rotate(axis, root, gravity, 0, -th, GV, 0)
        _outward(parent, jnt, anchor, axis, qvel, qacc, w, dw, acc, TV)
        _inward(parent, jnt, mass, inertia, gravcomp, GV, armature, damping, dofadr, anchor, axis, xipos, ximat,
                qvel, qacc, w, dw, acc, force, moment, gforce, gmoment, TV, tau, grav)
        for j in range(1, nj):
            tau_dyn[i, j - 1], tau_sta[i, j - 1] = tau[j], grav[j]
        _mv(xmat, site_body, site_pos, 0, TV, 0)
        for k in range(3):
            TV[0, k] += xpos[site_body, k]
        for a in range(anchor_body.shape[0] + 1):  # the joint anchors theta1..theta4 and the detached gripper, turned
            for k in range(3):
                TV[1, k] = (anchor[anchor_body[a], k] if a < anchor_body.shape[0] else TV[0, k]) - anchor[root, k]
            _rotate(axis, root, TV, 1, th, TV, 2)
            for k in range(3):
                parts[i, a + 1, k] = anchor[root, k] + TV[2, k]
        for k in range(3):
            parts[i, 0, k] = 0.0  # the attached gripper's centre is the origin of the line frame


@numba.njit(cache=CACHE, error_model="numpy")
def _rotate(A, ai, V, vi, angle, Out, oi):
    """Out[oi] = V[vi] turned by ``angle`` (rad) about the unit axis A[ai] (Rodrigues)."""
    s, c = math.sin(angle), math.cos(angle)
    d = (A[ai, 0] * V[vi, 0] + A[ai, 1] * V[vi, 1] + A[ai, 2] * V[vi, 2]) * (1.0 - c)
    x = A[ai, 1] * V[vi, 2] - A[ai, 2] * V[vi, 1]
    y = A[ai, 2] * V[vi, 0] - A[ai, 0] * V[vi, 2]
    z = A[ai, 0] * V[vi, 1] - A[ai, 1] * V[vi, 0]
    Out[oi, 0] = V[vi, 0] * c + x * s + A[ai, 0] * d
    Out[oi, 1] = V[vi, 1] * c + y * s + A[ai, 1] * d
    Out[oi, 2] = V[vi, 2] * c + z * s + A[ai, 2] * d


@numba.njit(cache=CACHE, error_model="numpy")
def _speed_factor(speed, b, rk, V):
    """eq. 2.29's scaling a / c of one sample (:func:`plir_twin.sim.dynamics.speed_scaling`)."""
    if speed <= 0.0:
        return 0.0
    A = V - b * rk
    if abs(A) <= 1e-12:
        return speed / (V / rk)
    a2 = speed * speed
    arg = (a2 * rk) ** 2 + 4.0 * A * a2 * V
    if A > 0.0 or arg >= 0.0:
        return speed / ((-a2 * rk + math.sqrt(arg)) / (2.0 * A))
    return speed / max(b, 1e-9)


@numba.njit(cache=CACHE, error_model="numpy")
def _limits_kernel(tau_sta, tau_dyn, qd, starts, lim, ic, current, battery, limit, out):
    """:func:`plir_twin.sim.dynamics.analyse_limits` sample by sample (eqs. 2.19, 2.21-2.31): ``current``,
    ``battery`` and the speed ``limit`` per sample written, and per candidate c (rows ``starts[c]:starts[c + 1]``)
    ``out[c]`` = the maxima of |tau| / tau_max, |tau_dyn| / its allowance, the speed ratio, the speed factor and the
    battery current."""
    torque, kg, res, V = lim[0], lim[1], lim[2], lim[3]
    for c in range(starts.shape[0] - 1):
        mt, md, ms, mf, mb = 0.0, 0.0, 0.0, 0.0, -np.inf
        for i in range(starts[c], starts[c + 1]):
            tot = ic
            for j in range(tau_sta.shape[1]):
                ts, td = tau_sta[i, j], tau_dyn[i, j]
                cur = abs(ts + td) / kg[j]
                current[i, j] = cur
                tot += cur
                mt = max(mt, abs(ts + td) / torque[j])
                allowed = torque[j] - abs(ts) if np.sign(td) * np.sign(ts) >= 0 else torque[j] + abs(ts)
                md = max(md, abs(td) / max(allowed, 1e-9))
                b = (V[j] - cur * res[j]) / kg[j]
                limit[i, j] = b
                speed = abs(qd[i, j])
                r = speed / b if b > 0.0 else (np.inf if speed > 0.0 or b < 0.0 else 0.0)
                ms = max(ms, min(r, SPEED_RATIO_ABOVE_STALL))
                mf = max(mf, _speed_factor(speed, b, kg[j], V[j]))
            battery[i] = tot
            mb = max(mb, tot)
        out[c, 0], out[c, 1], out[c, 2], out[c, 3], out[c, 4] = mt, md, ms, mf, mb


class BatchID:
    """:meth:`IDModel.inverse` and :meth:`IDModel.evaluate` over stacked arrays (module docstring).

    ``idm``: the :class:`~plir_twin.sim.dynamics.IDModel` whose compiled model, limits and step are used (the
    ``Twin`` owns one); only its ``model``, ``limits``, ``step_s`` and end-effector site are read."""

    def __init__(self, idm: IDModel):
        self.idm = idm
        self.model = m = idm.model
        self.limits: Limits = idm.limits
        self.step_s = idm.step_s
        self.joints = idm.joints
        if m.nq != m.nv or m.nv != m.njnt or m.njnt != 5:
            raise UnsupportedModel("BatchID needs one hinge per degree of freedom: the line rotation and four joints")
        parent = m.body_parentid.astype(np.int64)
        jnt = np.full(m.nbody, -1, np.int64)
        for j in range(m.njnt):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise UnsupportedModel(f"joint {m.joint(j).name}: only hinges are supported")
            b = m.jnt_bodyid[j]
            if jnt[b] >= 0:
                raise UnsupportedModel(f"body {m.body(b).name}: more than one joint")
            jnt[b] = j
        if any(parent[b] >= b for b in range(1, m.nbody)):
            raise UnsupportedModel("bodies must follow their parents")
        if np.any((m.body_mass[1:] > 0) & (m.body_gravcomp[1:] != 1.0)):
            raise UnsupportedModel("every body with mass must be gravity compensated (gravcomp 1): tau_dynamic carries no gravity here")
        axis = m.jnt_axis.astype(float)
        K = np.array([[[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]] for a in axis])
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self._tree = (parent, jnt, f(m.body_pos), f([_quat_mat(q) for q in m.body_quat]), f(m.jnt_pos), f(axis), K, f(K @ K),
                      f(m.qpos0[m.jnt_qposadr]), f(m.body_ipos), f([_quat_mat(q) for q in m.body_iquat]), f(m.body_mass),
                      f(m.body_inertia), f(m.body_gravcomp), f(m.opt.gravity[None]), f(m.dof_armature), f(m.dof_damping),
                      m.jnt_dofadr.astype(np.int64))
        self.site = m.site(idm.kin.config.ee_site).id
        self.site_body = int(m.site_bodyid[self.site])
        self._site_pos = f(m.site_pos[self.site][None])
        self._anchor_body = m.jnt_bodyid[1:5].astype(np.int64)
        self._root = int(m.jnt_bodyid[0])
        self.range = m.jnt_range.copy()
        self.limited = m.jnt_limited.astype(bool).copy()
        lim = self.limits
        self._lim = np.array([lim.torque_Nm, lim.motor_constant * lim.gear, lim.resistance, lim.supply_voltage], float)

    def equilibrium(self, q: np.ndarray) -> np.ndarray:
        """theta0 (N,) of eq. 2.1 for actuated angles ``q`` (4, N): the rotation about the line that brings the centre
        of mass, computed at theta0 = 0, under it (``atan2(y_c, -x_c)``, as :meth:`IDModel.inverse`)."""
        return self._inverse(np.asarray(q, float).T)["theta0"]

    def limits_inactive(self, q: np.ndarray) -> np.ndarray:
        """(N,) True where no limited joint is outside its range (with its margin): where this pass is mj_inverse's."""
        m = self.model
        ok = np.ones(q.shape[1], bool)
        for j in range(1, m.njnt):
            if self.limited[j]:
                lo, hi = self.range[j]
                ok &= (q[j - 1] >= lo + m.jnt_margin[j]) & (q[j - 1] <= hi - m.jnt_margin[j])
        return ok

    def inverse(self, q, qd, qdd) -> dict:
        """:meth:`IDModel.inverse` of (N, 4) arrays: ``theta0`` (N,), ``tau_static``, ``tau_dynamic`` (N, 4; N m) and
        ``parts`` (N, 6, 3; m)."""
        return self._inverse(q, qd, qdd)

    def _inverse(self, q, qd=None, qdd=None) -> dict:
        q = np.ascontiguousarray(q, float)
        qd = np.zeros_like(q) if qd is None else np.ascontiguousarray(qd, float)
        qdd = np.zeros_like(q) if qdd is None else np.ascontiguousarray(qdd, float)
        n = q.shape[0]
        out = {"theta0": np.empty(n), "tau_static": np.empty((n, 4)), "tau_dynamic": np.empty((n, 4)), "parts": np.empty((n, 6, 3))}
        _inverse_kernel(*self._tree, self.site_body, self._site_pos, self._anchor_body, self._root, q, qd, qdd, out["theta0"],
                        out["tau_static"], out["tau_dynamic"], out["parts"])
        return out

    # ------------------------------------------------------------------ evaluation
    def sample(self, splines) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """Every spline sampled on its own 15 ms grid (:func:`~plir_twin.sim.dynamics.sample_times`), stacked:
        (segment starts (C + 1,), [q, qd, qdd, jerk] each (N, 4), times from each spline's start (N,))."""
        for s in splines:
            d = float(s.t[-1]) - float(s.t[0])
            budget.check_trajectory(d, f"the ID model's trajectory ({d / self.step_s:.4g} samples at {self.step_s:g} s)")
        starts, values, times = sample_many(splines, self.step_s, 3)
        return starts, list(values), times

    def evaluate(self, splines) -> list[dict]:
        """:meth:`IDModel.evaluate` of each spline, as one stacked computation (candidates whose samples put a limited
        joint past its range are evaluated by the :class:`IDModel` itself, see the module docstring)."""
        splines = list(splines)
        if not splines:
            return []
        starts, (q, qd, qdd, jerk), t = self.sample(splines)
        inv = self._inverse(q, qd, qdd)
        ok = np.logical_and.reduceat(self.limits_inactive(q.T), starts[:-1])
        lim = analyse_limits_batch(inv["tau_static"], inv["tau_dynamic"], qd, self.limits, starts, self._lim)
        J = charges(t, lim["battery_current"], self.limits.component_current_A, starts)
        ratio = {k: lim["ratio"][k].tolist() for k in LIMITS}
        fac = {k: lim["factor"][k].tolist() for k in LIMITS}
        out = []
        for c, (a, b) in enumerate(zip(starts[:-1].tolist(), starts[1:].tolist())):
            if not ok[c]:
                out.append(self.idm.evaluate(splines[c]))
                continue
            factor = {k: fac[k][c] for k in LIMITS}
            JP, pen = penalised_charge(float(J[c]), factor)
            out.append({
                "time_s": t[a:b], "theta": q[a:b], "theta_dot": qd[a:b], "theta_ddot": qdd[a:b], "theta_dddot": jerk[a:b],
                "theta0": inv["theta0"][a:b], "tau_static": inv["tau_static"][a:b], "tau_dynamic": inv["tau_dynamic"][a:b],
                "parts": inv["parts"][a:b], "ratio": {k: ratio[k][c] for k in LIMITS}, "factor": factor,
                "current": lim["current"][a:b], "battery_current": lim["battery_current"][a:b], "speed_limit": lim["speed_limit"][a:b],
                "charge_C": float(J[c]), "charge_penalised_C": JP, "penalties_C": pen,
            })
        return out


def analyse_limits_batch(tau_static, tau_dynamic, theta_dot, limits: Limits, starts, packed=None) -> dict:
    """:func:`plir_twin.sim.dynamics.analyse_limits` (the ID model's currents, eqs. 2.19, 2.21-2.31) of stacked
    candidates: arrays (N, joints), candidate c the rows ``starts[c]:starts[c + 1]``; ``ratio`` and ``factor`` hold
    (C,) arrays, the per-sample arrays stay stacked. ``packed``: the limits as :class:`BatchID` keeps them."""
    if packed is None:
        packed = np.array([limits.torque_Nm, limits.motor_constant * limits.gear, limits.resistance, limits.supply_voltage], float)
    ts, td, w = (np.ascontiguousarray(a, float) for a in (tau_static, tau_dynamic, theta_dot))
    n, nc = ts.shape[0], len(starts) - 1
    current, battery, limit, mx = np.empty_like(ts), np.empty(n), np.empty_like(ts), np.empty((nc, 5))
    _limits_kernel(ts, td, w, np.asarray(starts, np.int64), packed, float(limits.component_current_A), current, battery, limit, mx)
    ratio_current = mx[:, 4] / limits.peak_current_A
    return {
        "ratio": {"torque": mx[:, 0], "speed": mx[:, 2], "current": ratio_current},
        "factor": {"torque": np.sqrt(mx[:, 1]), "speed": mx[:, 3], "current": np.sqrt(ratio_current)},
        "current": current, "battery_current": battery, "speed_limit": limit,
    }


def charges(time_s, battery_current_A, component_current_A: float, starts) -> np.ndarray:
    """J of eq. 2.33 (:func:`plir_twin.sim.dynamics.charge`, no window) of each stacked candidate: (C,) C."""
    t, i = np.asarray(time_s, float), np.asarray(battery_current_A, float) - component_current_A
    starts = np.asarray(starts)
    area = 0.5 * (i[1:] + i[:-1]) * np.diff(t)
    area[starts[1:-1] - 1] = 0.0  # a candidate's last sample and the next one's first are not an interval
    trap = np.add.reduceat(area, starts[:-1])
    duration = t[starts[1:] - 1] - t[starts[:-1]]
    return trap + component_current_A * duration

