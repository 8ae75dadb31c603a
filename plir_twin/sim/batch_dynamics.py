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


# ---------------------------------------------------------------- compiled kernels
# The samples go through in chunks of LANES: every array below has the chunk's samples as its last axis, so each step
# of the Newton-Euler pass is one short loop over contiguous lanes (which the compiler turns into SIMD instructions)
# and the cost of a call or a view is shared by LANES samples. Vectors (3, L), rotations (3, 3, L).
LANES = 128


@numba.njit(cache=CACHE, error_model="numpy")
def _mv(M, v, out):
    """out = M v: rotations M (3, 3, L) times a constant vector v (3,): (3, L)."""
    for i in range(3):
        for k in range(M.shape[2]):
            out[i, k] = M[i, 0, k] * v[0] + M[i, 1, k] * v[1] + M[i, 2, k] * v[2]


@numba.njit(cache=CACHE, error_model="numpy")
def _mm(A, B, out):
    """out = A B: rotations A (3, 3, L) times a constant B (3, 3)."""
    for i in range(3):
        for j in range(3):
            for k in range(A.shape[2]):
                out[i, j, k] = A[i, 0, k] * B[0, j] + A[i, 1, k] * B[1, j] + A[i, 2, k] * B[2, j]


@numba.njit(cache=CACHE, error_model="numpy")
def _mml(A, B, out):
    """out = A B of rotations (3, 3, L)."""
    for i in range(3):
        for j in range(3):
            for k in range(A.shape[2]):
                out[i, j, k] = A[i, 0, k] * B[0, j, k] + A[i, 1, k] * B[1, j, k] + A[i, 2, k] * B[2, j, k]


@numba.njit(cache=CACHE, error_model="numpy")
def _axpy(a, scale, b, out):
    """out = a + scale b of (3, L) vectors, ``scale`` a number."""
    for i in range(3):
        for k in range(a.shape[1]):
            out[i, k] = a[i, k] + scale * b[i, k]


@numba.njit(cache=CACHE, error_model="numpy")
def _cross_add(a, b, out):
    """out += a x b of (3, L) vectors."""
    for k in range(a.shape[1]):
        x = a[1, k] * b[2, k] - a[2, k] * b[1, k]
        y = a[2, k] * b[0, k] - a[0, k] * b[2, k]
        z = a[0, k] * b[1, k] - a[1, k] * b[0, k]
        out[0, k] += x
        out[1, k] += y
        out[2, k] += z


@numba.njit(cache=CACHE, error_model="numpy")
def _dot(a, b, k):
    return a[0, k] * b[0, k] + a[1, k] * b[1, k] + a[2, k] * b[2, k]


@numba.njit(cache=CACHE, error_model="numpy")
def _inertia_times(R, inertia, v, tmp, out):
    """out = R diag(inertia) R^T v: a body's inertia about its centre of mass (principal axes R (3, 3, L), moments
    ``inertia`` (3,), kg m^2) times vectors v (3, L); ``tmp`` (3, L) is work."""
    for i in range(3):
        for k in range(v.shape[1]):
            tmp[i, k] = inertia[i] * (R[0, i, k] * v[0, k] + R[1, i, k] * v[1, k] + R[2, i, k] * v[2, k])
    for i in range(3):
        for k in range(v.shape[1]):
            out[i, k] = R[i, 0, k] * tmp[0, k] + R[i, 1, k] * tmp[1, k] + R[i, 2, k] * tmp[2, k]


@numba.njit(cache=CACHE, error_model="numpy")
def _turn(axis, v, s, c, out):
    """out = v turned about the unit axes ``axis`` (3, L) by the angles whose sines and cosines are s, c (L,)
    (Rodrigues: v c + (axis x v) s + axis (axis . v)(1 - c))."""
    for k in range(v.shape[1]):
        d = _dot(axis, v, k) * (1.0 - c[k])
        x = axis[1, k] * v[2, k] - axis[2, k] * v[1, k]
        y = axis[2, k] * v[0, k] - axis[0, k] * v[2, k]
        z = axis[0, k] * v[1, k] - axis[1, k] * v[0, k]
        out[0, k] = v[0, k] * c[k] + x * s[k] + axis[0, k] * d
        out[1, k] = v[1, k] * c[k] + y * s[k] + axis[1, k] * d
        out[2, k] = v[2, k] * c[k] + z * s[k] + axis[2, k] * d


@numba.njit(cache=CACHE, error_model="numpy")
def _kinematics(tree, qpos, fk, T, Q):
    """Body frames at joint angles ``qpos`` (njnt, L), as ``mj_kinematics`` computes them, into ``fk`` = (xpos, xmat,
    anchor (the joint's anchor; the body origin where it has none), axis (the joint's world axis), xipos, ximat), each
    (nbody, 3[, 3], L); T (4, 3, L) and Q (2, 3, 3, L) are work."""
    parent, jnt, body_pos, body_R, jnt_pos, jnt_axis = tree[0], tree[1], tree[2], tree[3], tree[4], tree[5]
    K, K2, qpos0, body_ipos, inertia_R = tree[6], tree[7], tree[8], tree[9], tree[10]
    xpos, xmat, anchor, axis, xipos, ximat = fk
    L = qpos.shape[1]
    xpos[0], anchor[0], xmat[0] = 0.0, 0.0, 0.0
    for i in range(3):
        xmat[0, i, i] = 1.0
    for b in range(1, parent.shape[0]):
        p, j = parent[b], jnt[b]
        _mv(xmat[p], body_pos[b], T[0])
        _axpy(xpos[p], 1.0, T[0], xpos[b])
        _mm(xmat[p], body_R[b], xmat[b])
        if j >= 0:
            _mv(xmat[b], jnt_pos[j], T[0])
            _axpy(xpos[b], 1.0, T[0], anchor[b])
            _mv(xmat[b], jnt_axis[j], axis[b])
            for k in range(L):
                angle = qpos[j, k] - qpos0[j]
                s, c1 = math.sin(angle), 1.0 - math.cos(angle)
                for r in range(3):  # Rodrigues: I + K sin + K^2 (1 - cos)
                    for cc in range(3):
                        Q[0, r, cc, k] = (1.0 if r == cc else 0.0) + K[j, r, cc] * s + K2[j, r, cc] * c1
            _mml(xmat[b], Q[0], Q[1])
            xmat[b] = Q[1]
            _mv(xmat[b], jnt_pos[j], T[0])
            _axpy(anchor[b], -1.0, T[0], xpos[b])
        else:
            anchor[b] = xpos[b]
        _mv(xmat[b], body_ipos[b], T[0])
        _axpy(xpos[b], 1.0, T[0], xipos[b])
        _mm(xmat[b], inertia_R[b], ximat[b])


@numba.njit(cache=CACHE, error_model="numpy")
def _outward(tree, fk, qvel, qacc, ne, T):
    """Angular velocities ``w``, accelerations ``dw`` and the linear accelerations ``acc`` at each body's anchor
    (``ne``'s first three), outward from the root (no gravity: the model is gravity compensated)."""
    parent, jnt = tree[0], tree[1]
    anchor, axis = fk[2], fk[3]
    w, dw, acc = ne[0], ne[1], ne[2]
    w[0], dw[0], acc[0] = 0.0, 0.0, 0.0
    for b in range(1, parent.shape[0]):
        p, j = parent[b], jnt[b]
        _axpy(anchor[b], -1.0, anchor[p], T[0])
        acc[b] = acc[p]
        _cross_add(dw[p], T[0], acc[b])
        T[1] = 0.0
        _cross_add(w[p], T[0], T[1])
        _cross_add(w[p], T[1], acc[b])
        if j >= 0:
            for i in range(3):
                for k in range(qvel.shape[1]):
                    T[1, i, k] = axis[b, i, k] * qvel[j, k]
            _axpy(w[p], 1.0, T[1], w[b])
            for i in range(3):
                for k in range(qvel.shape[1]):
                    dw[b, i, k] = dw[p, i, k] + axis[b, i, k] * qacc[j, k]
            _cross_add(w[p], T[1], dw[b])
        else:
            w[b], dw[b] = w[p], dw[p]


@numba.njit(cache=CACHE, error_model="numpy")
def _inward(tree, fk, qvel, qacc, ne, gravity, T, tau, grav):
    """``qfrc_inverse`` (gravity compensated: M qacc + C qvel, plus armature and damping) and ``qfrc_gravcomp``
    (nv, L) into ``tau`` and ``grav``: forces and moments about each joint's anchor inward from the leaves, projected
    on the joint's axis (Section 2.2.1's ID model). A subtree's gravity compensation about an anchor a is
    (S - W a) x (-g), S the sum of m gravcomp xipos over its bodies and W that of m gravcomp; ``gravity`` (3, L)."""
    parent, jnt = tree[0], tree[1]
    mass, inertia, gravcomp, armature, damping, dofadr = tree[11], tree[12], tree[13], tree[15], tree[16], tree[17]
    anchor, axis, xipos, ximat = fk[2], fk[3], fk[4], fk[5]
    w, dw, acc, force, moment, gsum = ne
    nb, L = parent.shape[0], qvel.shape[1]
    gmass = np.zeros(nb)
    force[:], moment[:], gsum[:] = 0.0, 0.0, 0.0
    for b in range(nb - 1, 0, -1):
        _axpy(xipos[b], -1.0, anchor[b], T[0])  # c: the centre of mass from the anchor
        T[1] = 0.0
        _cross_add(w[b], T[0], T[1])
        T[2] = acc[b]
        _cross_add(dw[b], T[0], T[2])
        _cross_add(w[b], T[1], T[2])
        for i in range(3):
            for k in range(L):
                T[1, i, k] = mass[b] * T[2, i, k]  # the body's force
                force[b, i, k] += T[1, i, k]
        _inertia_times(ximat[b], inertia[b], dw[b], T[2], T[3])
        _axpy(moment[b], 1.0, T[3], moment[b])
        _inertia_times(ximat[b], inertia[b], w[b], T[2], T[3])
        _cross_add(w[b], T[3], moment[b])
        _cross_add(T[0], T[1], moment[b])
        gm = mass[b] * gravcomp[b]
        gmass[b] += gm
        _axpy(gsum[b], gm, xipos[b], gsum[b])
        j = jnt[b]
        if j >= 0:
            d = dofadr[j]
            _axpy(gsum[b], -gmass[b], anchor[b], T[0])
            T[1] = 0.0
            _cross_add(T[0], gravity, T[1])
            for k in range(L):
                tau[d, k] = _dot(axis[b], moment[b], k) + armature[d] * qacc[d, k] + damping[d] * qvel[d, k]
                grav[d, k] = -_dot(axis[b], T[1], k)
        p = parent[b]
        if p > 0:
            gmass[p] += gmass[b]
            _axpy(force[p], 1.0, force[b], force[p])
            _axpy(moment[p], 1.0, moment[b], moment[p])
            _axpy(gsum[p], 1.0, gsum[b], gsum[p])
            _axpy(anchor[b], -1.0, anchor[p], T[0])
            _cross_add(T[0], force[b], moment[p])


@numba.njit(cache=CACHE, error_model="numpy")
def _inverse_kernel(tree, site_body, site_pos, anchor_body, root, q, qd, qdd, theta0, tau_sta, tau_dyn, parts):
    """Every sample i of ``q``, ``qd``, ``qdd`` (N, 4; N a multiple of LANES): theta0 (eq. 2.1: the line rotation
    that brings the centre of mass, computed at theta0 = 0, under the line, atan2(y_c, -x_c)), then the Newton-Euler
    pass at it; rows i of ``theta0`` (N,), ``tau_sta``, ``tau_dyn`` (N, 4; N m) and ``parts`` (N, 6, 3; m) written.
    One kinematics pass per sample, at theta0 = 0: at theta0 the whole chain is that one turned by theta0 about the
    line (joint 0's axis through its anchor), which does not move, so the dynamic torques (no gravity in them, joint 0
    at rest) are the same, the static ones those of gravity turned by -theta0, the parts those turned by theta0."""
    nb, nj, L = tree[0].shape[0], tree[8].shape[0], LANES
    mass, gravity = tree[11], tree[14]
    msum = mass.sum()
    fk = (np.zeros((nb, 3, L)), np.zeros((nb, 3, 3, L)), np.zeros((nb, 3, L)), np.zeros((nb, 3, L)), np.zeros((nb, 3, L)),
          np.zeros((nb, 3, 3, L)))
    ne = (np.zeros((nb, 3, L)), np.zeros((nb, 3, L)), np.zeros((nb, 3, L)), np.zeros((nb, 3, L)), np.zeros((nb, 3, L)),
          np.zeros((nb, 3, L)))
    T, Q, G, GV = np.zeros((4, 3, L)), np.zeros((2, 3, 3, L)), np.zeros((3, L)), np.zeros((3, L))
    qpos, qvel, qacc, tau, grav = np.zeros((nj, L)), np.zeros((nj, L)), np.zeros((nj, L)), np.zeros((nj, L)), np.zeros((nj, L))
    s, c, th = np.zeros(L), np.zeros(L), np.zeros(L)
    for i in range(3):
        G[i] = gravity[i]
    xpos, xmat, anchor, axis, xipos = fk[0], fk[1], fk[2], fk[3], fk[4]
    for c0 in range(0, q.shape[0], L):
        for k in range(L):
            for j in range(1, nj):
                qpos[j, k], qvel[j, k], qacc[j, k] = q[c0 + k, j - 1], qd[c0 + k, j - 1], qdd[c0 + k, j - 1]
        _kinematics(tree, qpos, fk, T, Q)
        for k in range(L):
            cx, cy = 0.0, 0.0
            for b in range(1, nb):
                cx += mass[b] * xipos[b, 0, k]
                cy += mass[b] * xipos[b, 1, k]
            th[k] = theta0[c0 + k] = math.atan2(cy / msum, -(cx / msum))
            s[k], c[k] = math.sin(-th[k]), math.cos(th[k])
        _turn(axis[root], G, s, c, GV)
        _outward(tree, fk, qvel, qacc, ne, T)
        _inward(tree, fk, qvel, qacc, ne, GV, T, tau, grav)
        for k in range(L):
            s[k] = -s[k]
            for j in range(1, nj):
                tau_dyn[c0 + k, j - 1], tau_sta[c0 + k, j - 1] = tau[j, k], grav[j, k]
        parts[c0:c0 + L, 0] = 0.0  # the attached gripper's centre is the origin of the line frame
        _mv(xmat[site_body], site_pos, T[0])
        _axpy(T[0], 1.0, xpos[site_body], T[0])
        for a in range(anchor_body.shape[0] + 1):  # the joint anchors theta1..theta4 and the detached gripper, turned
            _axpy(anchor[anchor_body[a]] if a < anchor_body.shape[0] else T[0], -1.0, anchor[root], T[1])
            _turn(axis[root], T[1], s, c, T[2])
            for k in range(L):
                for i in range(3):
                    parts[c0 + k, a + 1, i] = anchor[root, i, k] + T[2, i, k]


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
                      f(m.body_inertia), f(m.body_gravcomp), f(m.opt.gravity), f(m.dof_armature), f(m.dof_damping),
                      m.jnt_dofadr.astype(np.int64))
        self.site = m.site(idm.kin.config.ee_site).id
        self.site_body = int(m.site_bodyid[self.site])
        self._site_pos = f(m.site_pos[self.site])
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
        n = len(q)
        padded = -(-n // LANES) * LANES  # the last chunk filled with the home pose at rest, and cut off
        arrays = [np.zeros((padded, 4)) for _ in range(3)]
        for a, x in zip(arrays, (q, qd, qdd)):
            if x is not None:
                a[:n] = x
        arrays[0][n:] = self.idm.kin.home
        out = {"theta0": np.empty(padded), "tau_static": np.empty((padded, 4)), "tau_dynamic": np.empty((padded, 4)),
               "parts": np.empty((padded, 6, 3))}
        _inverse_kernel(self._tree, self.site_body, self._site_pos, self._anchor_body, self._root, *arrays, out["theta0"],
                        out["tau_static"], out["tau_dynamic"], out["parts"])
        return {k: v[:n] for k, v in out.items()}

    # ------------------------------------------------------------------ evaluation
    def sample(self, splines) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """Every spline sampled on its own 15 ms grid (:func:`~plir_twin.sim.dynamics.sample_times`), stacked:
        (segment starts (C + 1,), [q, qd, qdd, jerk] each (N, 4), times from each spline's start (N,))."""
        starts, values, times = sample_many(splines, self.step_s, 3, check=self._check_durations)
        return starts, list(values), times

    def _check_durations(self, d: np.ndarray) -> None:
        """The work limit (:func:`plir_twin.budget.check_trajectory`) on the longest (or a non-finite) duration (s)."""
        worst = float(d[~np.isfinite(d)][0] if not np.isfinite(d).all() else d.max())
        budget.check_trajectory(worst, f"the ID model's trajectory ({worst / self.step_s:.4g} samples at {self.step_s:g} s)")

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
    area = 0.5 * (i[1:] + i[:-1]) * np.diff(t)  # area[k]: samples k and k + 1 (across a boundary: not an interval)
    # each candidate's own n - 1 intervals summed alone, so its J does not depend on the candidates beside it in the
    # batch (np.add.reduceat over a segment that includes the boundary's zero groups the pairwise sum differently)
    trap = np.array([area[s:e - 1].sum() for s, e in zip(starts[:-1], starts[1:])])
    duration = t[starts[1:] - 1] - t[starts[:-1]]
    return trap + component_current_A * duration



def warm() -> float:
    """Compile every kernel of this module and of :mod:`plir_twin.trajectory.batch_spline` into numba's on-disk cache
    by evaluating one command of the default robot (``make install`` runs it once, so the test suite's workers and the
    demo load the kernels instead of compiling them each: about 30 s of CPU on the 2-core machine). Returns the CPU
    seconds it took (s)."""
    import time

    from plir_twin.model.twin import Twin
    from plir_twin.resources import scenario_path
    from plir_twin.scenario import load
    from plir_twin.sim.dynamics import id_model
    from plir_twin.sim.solver import solve

    t0 = time.process_time()
    twin = Twin(None, "front")
    record = solve(load(scenario_path("tro_trajectory_1.toml")), twin)
    id_model(twin).evaluate_many([record.command.trajectory] * 2)
    return time.process_time() - t0
