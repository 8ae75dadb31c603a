"""The ID model over arrays: every sample of every candidate of a generation in one call (issue 28, item 2).

:class:`BatchID` computes what :meth:`plir_twin.sim.dynamics.IDModel.inverse` computes with ``mj_inverse`` (Section
2.2.1; theta0 at its equilibrium, eq. 2.1; torques in N m) as a recursive Newton-Euler pass compiled with numba, one
sample at a time over all samples of all candidates in one call, read from the same compiled ``MjModel``; it agrees
with ``mj_inverse`` to round-off. :meth:`BatchID.evaluate` is :meth:`IDModel.evaluate` (limits of eqs. 2.19-2.31,
charges of eqs. 2.33/4.3) for a list of splines: the splines sampled in one compiled call
(:func:`plir_twin.trajectory.batch_spline.sample_many`), the torques, then the limits and charges in two more
(:mod:`plir_twin.sim.batch_limits`). What is supported and the fallback: docs/trajectories.md#the-id-model-over-arrays-simbatch_dynamicspy.
"""

from __future__ import annotations

import math

import mujoco
import numba
import numpy as np

from plir_twin import budget
from plir_twin.sim.batch_limits import analyse_limits_batch, charges
from plir_twin.sim.dynamics import LIMITS, PENALTY_CURRENT_C, PENALTY_SPEED_C, PENALTY_TORQUE_C, IDModel, Limits
from plir_twin.trajectory.batch_spline import CACHE, sample_many


class UnsupportedModel(ValueError):
    """The model has a joint type or a tree this pass does not cover."""


def _quat_mat(quat) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out.reshape(3, 3)


# ---------------------------------------------------------------- compiled kernels
# The samples go through in chunks of LANES: the work arrays hold the chunk's samples on their last axis (S (nbody, 39,
# L), F (nbody, 9, L)) and each body's step of the Newton-Euler pass is one loop over the lanes whose body is straight
# scalar code on the parent's values (no array views, no temporaries): the forward kinematics, the velocities and the
# accelerations in one outward sweep, the forces, moments and the gravity sums in one inward sweep. The body tree is
# packed by BatchID (``topo`` (nbody, 3) ints: parent, joint, dof, -1 for none; ``body`` (nbody, NB) floats, columns
# below), with each body's joint rotation folded into its constants: R_b = R_p (B + B K sin + B K^2 (1 - cos))
# (Rodrigues, B the body's rotation in its parent, K the joint axis' cross-product matrix), its anchor
# x_p + R_p (b + B j) (b the body's position in its parent, j the joint's position in the body), its world axis R_p B a.
LANES = 128
#: columns of ``body``: anchor offset in the parent (3), B, B K, B K^2 (9 each, row-major), the joint's position in the
#: body (3), B a (3), the centre of mass in the body (3), its principal axes (9), mass (kg), principal moments (kg m^2;
#: 3), mass x gravcomp, the subtree's sum of it, armature, damping, qpos0 of the body's joint (rad)
C_OFF, C_B, C_BK, C_BK2, C_JP, C_AX, C_IPOS, C_IR, C_M, C_I, C_GM, C_GSUB, C_ARM, C_DAMP, C_Q0 = 0, 3, 12, 21, 30, 33, 36, 39, 48, 49, 52, 53, 54, 55, 56
NB = 57
#: rows of S: xpos, xmat (row-major), anchor, world axis, xipos, ximat, w, dw, acc at the anchor
S_X, S_R, S_A, S_AX, S_XI, S_RI, S_W, S_DW, S_ACC = 0, 3, 12, 15, 18, 21, 30, 33, 36


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _load9(P, o, k):
    """The rotation in rows o..o+8 of P (row-major) at lane k, as nine numbers."""
    a, b, c = _get3(P, o, k)
    d, e, f = _get3(P, o + 3, k)
    g, h, i = _get3(P, o + 6, k)
    return (a, b, c, d, e, f, g, h, i)


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _take(g, o, n):
    """g[o:o + n] as a tuple of n (3 or 9) numbers: constants held in registers through a loop over lanes."""
    if n == 3:
        return (g[o], g[o + 1], g[o + 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return (g[o], g[o + 1], g[o + 2], g[o + 3], g[o + 4], g[o + 5], g[o + 6], g[o + 7], g[o + 8])


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _joint9(B, BK, BK2, s, c1):
    """B + B K s + B K^2 c1: a body's rotation in its parent at its joint angle (Rodrigues; module comment)."""
    return (B[0] + BK[0] * s + BK2[0] * c1, B[1] + BK[1] * s + BK2[1] * c1, B[2] + BK[2] * s + BK2[2] * c1,
            B[3] + BK[3] * s + BK2[3] * c1, B[4] + BK[4] * s + BK2[4] * c1, B[5] + BK[5] * s + BK2[5] * c1,
            B[6] + BK[6] * s + BK2[6] * c1, B[7] + BK[7] * s + BK2[7] * c1, B[8] + BK[8] * s + BK2[8] * c1)


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _mul9(a, b):
    """a b of two row-major rotations (nine numbers each)."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7], a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7], a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7], a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _mv3(r, v0, v1, v2):
    """r v of a row-major rotation (nine numbers) and a vector."""
    return r[0] * v0 + r[1] * v1 + r[2] * v2, r[3] * v0 + r[4] * v1 + r[5] * v2, r[6] * v0 + r[7] * v1 + r[8] * v2


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _mtv3(r, v0, v1, v2):
    """r^T v, as :func:`_mv3`."""
    return r[0] * v0 + r[3] * v1 + r[6] * v2, r[1] * v0 + r[4] * v1 + r[7] * v2, r[2] * v0 + r[5] * v1 + r[8] * v2


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _get3(P, o, k):
    """Rows o..o+2 of P at lane k."""
    return P[o * LANES + k], P[(o + 1) * LANES + k], P[(o + 2) * LANES + k]


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _put9(P, o, k, v):
    """Rows o..o+8 of P at lane k = the nine numbers v."""
    _put3(P, o, k, (v[0], v[1], v[2]))
    _put3(P, o + 3, k, (v[3], v[4], v[5]))
    _put3(P, o + 6, k, (v[6], v[7], v[8]))


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _put3(P, o, k, v):
    P[o * LANES + k], P[(o + 1) * LANES + k], P[(o + 2) * LANES + k] = v[0], v[1], v[2]


@numba.njit(cache=CACHE, error_model="numpy")
def _rotations(Pp, Pb, g, J, n):
    """The body's rotation R (xmat) and its principal axes' (ximat), rows S_R and S_RI of ``Pb``: :func:`_outward_body`."""
    B, BK, BK2, IR = _take(g, C_B, 9), _take(g, C_BK, 9), _take(g, C_BK2, 9), _take(g, C_IR, 9)
    for k in range(n):  # loops over the lanes of a few arrays each, which the compiler vectorises
        R = _mul9(_load9(Pp, S_R, k), _joint9(B, BK, BK2, J[k], J[LANES + k]))
        _put9(Pb, S_R, k, R)
    for k in range(n):
        RI = _mul9(_load9(Pb, S_R, k), IR)
        _put9(Pb, S_RI, k, RI)


@numba.njit(cache=CACHE, error_model="numpy")
def _positions(Pp, Pb, g, n):
    """The body's origin, its joint's anchor and world axis and its centre of mass (rows S_X, S_A, S_AX, S_XI of
    ``Pb``) from its parent's frame and its rotation: :func:`_outward_body`."""
    off, jp, ax, ip = _take(g, C_OFF, 3), _take(g, C_JP, 3), _take(g, C_AX, 3), _take(g, C_IPOS, 3)
    for k in range(n):
        Rp, R = _load9(Pp, S_R, k), _load9(Pb, S_R, k)
        o, u = _mv3(Rp, off[0], off[1], off[2]), _mv3(R, jp[0], jp[1], jp[2])
        xp = _get3(Pp, S_X, k)
        a = (xp[0] + o[0], xp[1] + o[1], xp[2] + o[2])
        x = (a[0] - u[0], a[1] - u[1], a[2] - u[2])
        c = _mv3(R, ip[0], ip[1], ip[2])
        _put3(Pb, S_X, k, x)
        _put3(Pb, S_A, k, a)
        _put3(Pb, S_AX, k, _mv3(Rp, ax[0], ax[1], ax[2]))
        _put3(Pb, S_XI, k, (x[0] + c[0], x[1] + c[1], x[2] + c[2]))


@numba.njit(cache=CACHE, error_model="numpy")
def _outward_body(Pp, Pb, g, J, n):
    """One body's frame (as ``mj_kinematics``), angular velocity and acceleration and its anchor's linear acceleration
    (no gravity: the model is gravity compensated), lanes 0..n-1, into its rows ``Pb`` (39, L) of S from its
    parent's ``Pp``: ``g`` its constants, ``J`` (4 L,) its joint's rows of the angle's sin and 1 - cos, the speed
    (rad/s) and the acceleration (rad/s^2) (joint 0's, at rest, for a body without joint)."""
    _rotations(Pp, Pb, g, J, n)
    _positions(Pp, Pb, g, n)
    _velocities(Pp, Pb, J, n)


@numba.njit(cache=CACHE, error_model="numpy")
def _velocities(Pp, Pb, J, n):
    """The second half of :func:`_outward_body`: the body's angular velocity and acceleration and its anchor's linear
    acceleration from its parent's and its joint's (its frame already in ``Pb``)."""
    for k in range(n):
        e, a, ap = _get3(Pb, S_AX, k), _get3(Pb, S_A, k), _get3(Pp, S_A, k)
        r0, r1, r2 = a[0] - ap[0], a[1] - ap[1], a[2] - ap[2]
        w0, w1, w2 = _get3(Pp, S_W, k)
        d0, d1, d2 = _get3(Pp, S_DW, k)
        acc = _get3(Pp, S_ACC, k)
        v = _cross(w0, w1, w2, r0, r1, r2)
        t, h = _cross(d0, d1, d2, r0, r1, r2), _cross(w0, w1, w2, v[0], v[1], v[2])
        _put3(Pb, S_ACC, k, (acc[0] + t[0] + h[0], acc[1] + t[1] + h[1], acc[2] + t[2] + h[2]))
        qv, qa = J[2 * LANES + k], J[3 * LANES + k]
        j0, j1, j2 = e[0] * qv, e[1] * qv, e[2] * qv
        _put3(Pb, S_W, k, (w0 + j0, w1 + j1, w2 + j2))
        t = _cross(w0, w1, w2, j0, j1, j2)
        _put3(Pb, S_DW, k, (d0 + e[0] * qa + t[0], d1 + e[1] * qa + t[1], d2 + e[2] * qa + t[2]))


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _fixed(topo, b):
    """Body b hangs from the world by the line rotation (joint 0, at rest) or by nothing: its frame is the same in
    every sample (set once per call), and its forces reach no output (joint 0's torque is not one)."""
    return topo[b, 0] == 0 and topo[b, 1] <= 0


@numba.njit(cache=CACHE, error_model="numpy")
def _outward(topo, body, JS, S, n):
    """:func:`_outward_body` root to leaves; ``JS`` (njnt, 4 L) the joints' rows (:func:`_outward_body`);
    S[0] (the world) is set by the caller. A body without joint reads joint 0's rows, which its zero
    constants (B K, B K^2, j, B a) cancel."""
    for b in range(1, topo.shape[0]):
        if not _fixed(topo, b):
            _outward_body(S[topo[b, 0]], S[b], body[b], JS[max(topo[b, 1], 0)], n)


@numba.njit(cache=CACHE, error_model="numpy")
def _inward_body(Pb, Pp, Fb, Fp, g, gv, n, to_parent):
    """One body's share of the inward sweep, lanes 0..n-1: its force (rows 0-2 of ``Fb`` (9 L,)), moment about its
    anchor (3-5) and gravity sum (6-8) added to its children's, then (``to_parent``) carried to its parent's ``Fp``.
    ``Pb``/``Pp`` (39 L,) the body's and its parent's rows of S, ``g`` its constants, ``gv`` (3, L) the gravity."""
    m, gm, I0, I1, I2 = g[C_M], g[C_GM], g[C_I], g[C_I + 1], g[C_I + 2]
    for k in range(n):
        xi, a, acc = _get3(Pb, S_XI, k), _get3(Pb, S_A, k), _get3(Pb, S_ACC, k)
        c0, c1, c2 = xi[0] - a[0], xi[1] - a[1], xi[2] - a[2]  # the centre of mass from the anchor
        w0, w1, w2 = _get3(Pb, S_W, k)
        d0, d1, d2 = _get3(Pb, S_DW, k)
        v = _cross(w0, w1, w2, c0, c1, c2)
        t, h = _cross(d0, d1, d2, c0, c1, c2), _cross(w0, w1, w2, v[0], v[1], v[2])
        f0, f1, f2 = m * (acc[0] + t[0] + h[0]), m * (acc[1] + t[1] + h[1]), m * (acc[2] + t[2] + h[2])
        RI = _load9(Pb, S_RI, k)
        q = _mtv3(RI, d0, d1, d2)
        q = _mv3(RI, I0 * q[0], I1 * q[1], I2 * q[2])  # the inertia about the centre of mass times dw
        h = _mtv3(RI, w0, w1, w2)
        h = _mv3(RI, I0 * h[0], I1 * h[1], I2 * h[2])
        t, u = _cross(w0, w1, w2, h[0], h[1], h[2]), _cross(c0, c1, c2, f0, f1, f2)
        F = _load9(Fb, 0, k)
        F = (F[0] + f0, F[1] + f1, F[2] + f2, F[3] + q[0] + t[0] + u[0], F[4] + q[1] + t[1] + u[1], F[5] + q[2] + t[2] + u[2],
             F[6] + gm * xi[0], F[7] + gm * xi[1], F[8] + gm * xi[2])
        for i in range(9):
            Fb[i * LANES + k] = F[i]
        if to_parent:
            ap = _get3(Pp, S_A, k)
            u = _cross(a[0] - ap[0], a[1] - ap[1], a[2] - ap[2], F[0], F[1], F[2])
            P = _load9(Fp, 0, k)
            P = (P[0] + F[0], P[1] + F[1], P[2] + F[2], P[3] + F[3] + u[0], P[4] + F[4] + u[1], P[5] + F[5] + u[2],
                 P[6] + F[6], P[7] + F[7], P[8] + F[8])
            for i in range(9):
                Fp[i * LANES + k] = P[i]


@numba.njit(cache=CACHE, error_model="numpy")
def _project(Pb, Fb, g, gv, J, tau, grav, n):
    """A joint's ``qfrc_inverse`` (its body's moment on its axis, plus armature and damping) and ``qfrc_gravcomp`` (the
    subtree's gravity compensation about its anchor a, (S - W a) x (-g), on its axis; W the subtree's sum of m
    gravcomp) into ``tau``, ``grav`` (L,)."""
    arm, damp, gs = g[C_ARM], g[C_DAMP], g[C_GSUB]
    for k in range(n):
        e, a, M, G = _get3(Pb, S_AX, k), _get3(Pb, S_A, k), _get3(Fb, 3, k), _get3(Fb, 6, k)
        tau[k] = e[0] * M[0] + e[1] * M[1] + e[2] * M[2] + arm * J[3 * LANES + k] + damp * J[2 * LANES + k]
        t = _cross(G[0] - gs * a[0], G[1] - gs * a[1], G[2] - gs * a[2], gv[0, k], gv[1, k], gv[2, k])
        grav[k] = -(e[0] * t[0] + e[1] * t[1] + e[2] * t[2])


@numba.njit(cache=CACHE, error_model="numpy")
def _inward(topo, body, S, F, gv, JS, tau, grav, n):
    """``qfrc_inverse`` (M qacc + C qvel, plus armature and damping) and ``qfrc_gravcomp`` into ``tau``, ``grav``
    (njnt, L): :func:`_inward_body` from the leaves inward, each joint's body projected (:func:`_project`)."""
    F[:, :] = 0.0
    for b in range(topo.shape[0] - 1, 0, -1):
        p, j = topo[b, 0], topo[b, 1]
        if _fixed(topo, b):  # its force feeds only the line rotation's torque, which no output reads
            continue
        _inward_body(S[b], S[p], F[b], F[p], body[b], gv, n, p > 0)
        if j >= 0:
            _project(S[b], F[b], body[b], gv, JS[j], tau[j], grav[j], n)


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _turned(Pr, k, s, c, v0, v1, v2):
    """(v0, v1, v2) turned about the root's world axis (its rows ``Pr`` of S) at lane k by the angle of sine s and
    cosine c (Rodrigues)."""
    a0, a1, a2 = _get3(Pr, S_AX, k)
    d = (a0 * v0 + a1 * v1 + a2 * v2) * (1.0 - c)
    return (v0 * c + (a1 * v2 - a2 * v1) * s + a0 * d, v1 * c + (a2 * v0 - a0 * v2) * s + a1 * d,
            v2 * c + (a0 * v1 - a1 * v0) * s + a2 * d)


@numba.njit(cache=CACHE, error_model="numpy")
def _equilibrium(body, S, c0, n, theta0, th_sc):
    """theta0 of eq. 2.1 of lanes 0..n-1 (the line rotation that brings the centre of mass, computed at theta0 = 0,
    under the line: atan2(y_c, -x_c)) into ``theta0[c0:]``, with its sine and cosine into ``th_sc`` (2, L)."""
    msum = body[:, C_M].sum()
    for k in range(n):
        cx, cy = 0.0, 0.0
        for b in range(1, body.shape[0]):
            cx += body[b, C_M] * S[b, S_XI * LANES + k]
            cy += body[b, C_M] * S[b, (S_XI + 1) * LANES + k]
        y, x = cy / msum, -(cx / msum)
        theta0[c0 + k] = math.atan2(y, x)
        r = math.sqrt(x * x + y * y)  # sin and cos of atan2(y, x), without calling them
        th_sc[0, k], th_sc[1, k] = (y / r, x / r) if r > 0.0 else (0.0, 1.0)


#: fdlibm's (k_sin.c, k_cos.c) minimax polynomials on [-pi/4, pi/4] and a three-part pi/2 (Cody and Waite) for the
#: reduction: sin and cos to about an ulp for |x| < 2^19 rad, as straight code the compiler vectorises over lanes
#: (libm's sin and cos are calls, one lane at a time).
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04, 2.75573137070700676789e-06,
      -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05, -2.75573143513906633035e-07,
      2.08757232129817482790e-09, -1.13596475577881948265e-11)
_PIO2 = (1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624879595063154e-21)
_SINCOS_MAX = 524288.0


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _sincos(x):
    """(sin x, 1 - cos x) of an angle (rad; |x| < ``_SINCOS_MAX``, else :func:`_angles` calls libm): the nearest
    multiple n of pi/2 taken off, the polynomials on the rest r, then the quadrant n mod 4."""
    n = math.floor(x * 0.636619772367581343076 + 0.5)
    r = ((x - n * _PIO2[0]) - n * _PIO2[1]) - n * _PIO2[2]
    z = r * r
    s = r + z * r * (_S[0] + z * (_S[1] + z * (_S[2] + z * (_S[3] + z * (_S[4] + z * _S[5])))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + ((1.0 - w) - hz + z * z * (_C[0] + z * (_C[1] + z * (_C[2] + z * (_C[3] + z * (_C[4] + z * _C[5]))))))
    q = n - 4.0 * math.floor(n * 0.25)  # n mod 4, kept a float (AVX2 has no vector conversion to 64-bit integers)
    sn = s if q == 0.0 else (c if q == 1.0 else (-s if q == 2.0 else -c))
    cs = c if q == 0.0 else (-s if q == 1.0 else (-c if q == 2.0 else s))
    return sn, 1.0 - cs


@numba.njit(cache=CACHE, error_model="numpy")
def _angles(q, c0, n, j, q0, buf, row):
    """Rows 0 and 1 of ``row`` (4 L,): sin and 1 - cos of joint j's angle q[c0 + k, j - 1] - q0 (rad), lanes 0..n-1."""
    for k in range(n):
        buf[k] = q[c0 + k, j - 1] - q0
    for k in range(n):
        row[k], row[LANES + k] = _sincos(buf[k])
    for k in range(n):
        if not abs(buf[k]) < _SINCOS_MAX:  # far out (or not finite): libm's reduction
            row[k], row[LANES + k] = math.sin(buf[k]), 1.0 - math.cos(buf[k])


@numba.njit(cache=CACHE, error_model="numpy")
def _inverse_kernel(topo, body, site_body, site_pos, anchor_body, root, gravity, q, qd, qdd, theta0, tau_sta, tau_dyn, parts):
    """Every sample i of ``q``, ``qd``, ``qdd`` (N, 4): theta0 (eq. 2.1), then the Newton-Euler pass at it; rows i of
    ``theta0`` (N,), ``tau_sta``, ``tau_dyn`` (N, 4; N m) and ``parts`` (N, 6, 3; m) written. One kinematics pass per
    sample, at theta0 = 0: at theta0 the whole chain is that one turned by theta0 about the line (joint 0's axis
    through its anchor), which does not move, so the dynamic torques (no gravity in them, joint 0 at rest) are the
    same, the static ones those of gravity turned by -theta0, the parts those turned by theta0."""
    nb, nj, L = topo.shape[0], q.shape[1] + 1, LANES
    S, F = np.zeros((nb, 39 * L)), np.zeros((nb, 9 * L))
    JS, tau, grav = np.zeros((nj, 4 * L)), np.zeros((nj, L)), np.zeros((nj, L))
    th_sc, gv = np.zeros((2, L)), np.zeros((3, L))
    for i in range(3):
        S[0, (S_R + 4 * i) * L:(S_R + 4 * i + 1) * L] = 1.0
    jq0 = np.zeros(nj)
    for b in range(nb):
        if topo[b, 1] >= 0:
            jq0[topo[b, 1]] = body[b, C_Q0]
    JS[0, :L], JS[0, L:2 * L] = math.sin(-jq0[0]), 1.0 - math.cos(-jq0[0])  # the line rotation, at rest at 0
    every = JS.shape[1] // 4  # all LANES lanes, as a runtime integer (a literal 128 would compile the pass twice)
    for b in range(1, nb):  # a body on the world at rest (the line rotation's): the same in every lane, once
        if _fixed(topo, b):
            _outward_body(S[0], S[b], body[b], JS[max(topo[b, 1], 0)], every)
    buf, W = np.empty(L), np.empty(15 * L)
    for c0 in range(0, q.shape[0], L):
        n = min(L, q.shape[0] - c0)
        for j in range(1, nj):
            _angles(q, c0, n, j, jq0[j], buf, JS[j])
            for k in range(n):
                JS[j, 2 * L + k], JS[j, 3 * L + k] = qd[c0 + k, j - 1], qdd[c0 + k, j - 1]
        _outward(topo, body, JS, S, n)
        _equilibrium(body, S, c0, n, theta0, th_sc)
        for k in range(n):
            gv[0, k], gv[1, k], gv[2, k] = _turned(S[root], k, -th_sc[0, k], th_sc[1, k], gravity[0], gravity[1], gravity[2])
        _inward(topo, body, S, F, gv, JS, tau, grav, n)
        for k in range(n):
            for j in range(1, nj):
                tau_dyn[c0 + k, j - 1], tau_sta[c0 + k, j - 1] = tau[j, k], grav[j, k]
        _parts(S, site_body, site_pos, anchor_body, root, th_sc, c0, n, parts, W)


@numba.njit(cache=CACHE, error_model="numpy")
def _part_lanes(Pr, Pb, site_pos, sn, cs, n, W, site):
    """One part at lanes 0..n-1 into rows 0-2 of ``W`` (3 L,; m): the anchor of the body whose rows of S are ``Pb``
    (with ``site``: the point ``site_pos`` of its frame), turned by theta0 (sine ``sn`` and cosine ``cs`` (L,))
    about the line (the root's rows ``Pr``: its anchor and world axis)."""
    p0, p1, p2 = (site_pos[0], site_pos[1], site_pos[2]) if site else (0.0, 0.0, 0.0)
    for k in range(n):  # the anchor a as R 0 + a (the same numbers), or the site as x + R p: one loop, no branch
        r0, r1, r2 = _get3(Pr, S_A, k)
        v0, v1, v2 = _mv3(_load9(Pb, S_R, k), p0, p1, p2)
        x0, x1, x2 = _get3(Pb, S_X if site else S_A, k)
        t0, t1, t2 = _turned(Pr, k, sn[k], cs[k], (v0 + x0) - r0, (v1 + x1) - r1, (v2 + x2) - r2)
        _put3(W, 0, k, (r0 + t0, r1 + t1, r2 + t2))


@numba.njit(cache=CACHE, error_model="numpy")
def _parts(S, site_body, site_pos, anchor_body, root, th_sc, c0, n, parts, W):
    """parts[c0 + k] (6, 3; m): the attached gripper's centre (the line frame's origin), the joint anchors theta1..theta4
    and the detached gripper's site, turned by theta0 about the line; each part over the lanes (:func:`_part_lanes`)
    into the work rows ``W`` (15 L,), then copied sample by sample."""
    na = anchor_body.shape[0]
    for a in range(na + 1):
        b = anchor_body[a] if a < na else site_body
        _part_lanes(S[root], S[b], site_pos, th_sc[0], th_sc[1], n, W[3 * a * LANES:], a == na)
    for k in range(n):
        parts[c0 + k, 0] = 0.0
        for a in range(na + 1):
            for i in range(3):
                parts[c0 + k, a + 1, i] = W[(3 * a + i) * LANES + k]


def _pose_in_host(m, parent: np.ndarray, kept: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each body's host (itself where ``kept``, else its parent's host: a body without joint welded to it) and its
    pose in the host's frame: ``host`` (nbody,), positions (nbody, 3; m) and rotations (nbody, 3, 3)."""
    host, pos, rot = np.arange(m.nbody), np.zeros((m.nbody, 3)), np.tile(np.eye(3), (m.nbody, 1, 1))
    for b in range(1, m.nbody):
        if not kept[b]:
            p = parent[b]
            host[b], pos[b], rot[b] = host[p], pos[p] + rot[p] @ m.body_pos[b], rot[p] @ _quat_mat(m.body_quat[b])
    return host, pos, rot


def _merged_inertia(m, members, pos, rot) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (3,; m), principal moments (3,; kg m^2) and axes (9,: a rotation, row-major, its columns the axes) of the bodies
    ``members`` welded into one, each at its pose (``pos``, ``rot``) in the host's frame (parallel axes)."""
    mass = sum(float(m.body_mass[b]) for b in members)
    coms = {b: pos[b] + rot[b] @ m.body_ipos[b] for b in members}
    com = sum(m.body_mass[b] * coms[b] for b in members) / mass if mass > 0 else np.zeros(3)
    inertia = np.zeros((3, 3))
    for b in members:
        R, d = rot[b] @ _quat_mat(m.body_iquat[b]), coms[b] - com
        inertia += R @ np.diag(m.body_inertia[b]) @ R.T + m.body_mass[b] * (d @ d * np.eye(3) - np.outer(d, d))
    moments, axes = np.linalg.eigh(inertia)
    return mass, com, moments, axes.ravel()


def _pack_tree(m, parent: np.ndarray, jnt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernels' body tree of model ``m`` (module comment above the kernels), ``topo`` (nb, 3) and ``body`` (nb, NB), a
    body without joint below a moving one welded into its parent (mass, centre of mass, inertia merged); ``parent``,
    ``jnt`` (nbody,). Also each body's kernel body (nbody,) and pose there (positions (nbody, 3) m, rotations (nbody, 3, 3))."""
    kept = (jnt >= 0) | (parent <= 0)
    host, pos, rot = _pose_in_host(m, parent, kept)
    old = np.flatnonzero(kept)
    new = np.cumsum(kept) - 1
    nb = len(old)
    topo = np.full((nb, 3), -1, np.int64)
    body = np.zeros((nb, NB))
    for i, b in enumerate(old):
        p, g, j = parent[b], body[i], jnt[b]
        B = rot[p] @ _quat_mat(m.body_quat[b])
        topo[i, 0], topo[i, 1] = new[host[p]], j
        g[C_OFF:C_OFF + 3], g[C_B:C_B + 9] = pos[p] + rot[p] @ m.body_pos[b], B.ravel()
        members = [c for c in range(m.nbody) if host[c] == b]
        if len(members) == 1:  # the body alone: MuJoCo's own constants, unchanged
            g[C_IPOS:C_IPOS + 3], g[C_IR:C_IR + 9] = m.body_ipos[b], _quat_mat(m.body_iquat[b]).ravel()
            g[C_M], g[C_I:C_I + 3] = m.body_mass[b], m.body_inertia[b]
        else:
            g[C_M], g[C_IPOS:C_IPOS + 3], g[C_I:C_I + 3], g[C_IR:C_IR + 9] = _merged_inertia(m, members, pos, rot)
        g[C_GM] = sum(m.body_mass[c] * m.body_gravcomp[c] for c in members)
        if j >= 0:
            a, d = m.jnt_axis[j].astype(float), m.jnt_dofadr[j]
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            topo[i, 2] = d
            g[C_BK:C_BK + 9], g[C_BK2:C_BK2 + 9] = (B @ K).ravel(), (B @ K @ K).ravel()
            g[C_OFF:C_OFF + 3] = g[C_OFF:C_OFF + 3] + B @ m.jnt_pos[j]
            g[C_JP:C_JP + 3], g[C_AX:C_AX + 3] = m.jnt_pos[j], B @ a
            g[C_ARM], g[C_DAMP], g[C_Q0] = m.dof_armature[d], m.dof_damping[d], m.qpos0[m.jnt_qposadr[j]]
    body[:, C_GSUB] = body[:, C_GM]
    for i in range(nb - 1, 0, -1):  # the subtree sums W of m gravcomp (children follow their parents)
        if topo[i, 0] > 0:
            body[topo[i, 0], C_GSUB] += body[i, C_GSUB]
    return topo, np.ascontiguousarray(body), new[host], pos, rot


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
        self._topo, self._body, kbody, kpos, krot = _pack_tree(m, parent, jnt)
        self._gravity = np.ascontiguousarray(m.opt.gravity, float)
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self.site = m.site(idm.kin.config.ee_site).id
        self.site_body = int(m.site_bodyid[self.site])
        self._site_host = int(kbody[self.site_body])  # the site's body in the kernels' tree, and its position there
        self._site_pos = f(kpos[self.site_body] + krot[self.site_body] @ m.site_pos[self.site])
        self._anchor_body = kbody[m.jnt_bodyid[1:5]].astype(np.int64)
        self._root = int(kbody[m.jnt_bodyid[0]])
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
        q = np.ascontiguousarray(q, float)
        qd, qdd = (np.zeros((n, 4)) if x is None else np.ascontiguousarray(x, float) for x in (qd, qdd))
        out = {"theta0": np.empty(n), "tau_static": np.empty((n, 4)), "tau_dynamic": np.empty((n, 4)), "parts": np.empty((n, 6, 3))}
        _inverse_kernel(self._topo, self._body, self._site_host, self._site_pos, self._anchor_body, self._root, self._gravity, q, qd, qdd,
                        out["theta0"], out["tau_static"], out["tau_dynamic"], out["parts"])
        return out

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
        return self._records(splines, starts, ok, t, (q, qd, qdd, jerk), inv, lim, J)

    def _records(self, splines, starts, ok, t, values, inv, lim, J) -> list[dict]:
        """:meth:`evaluate`'s dicts, one pass: each candidate's rows of the stacked arrays (views), its limits' ratios
        and factors, and J^P of eq. 4.3 computed over all candidates at once (:func:`~plir_twin.sim.dynamics.penalised_charge`'s operations in
        its order, so the same numbers)."""
        k = {"torque": PENALTY_TORQUE_C, "speed": PENALTY_SPEED_C, "current": PENALTY_CURRENT_C}
        pen = {n: ((np.maximum(lim["factor"][n], 1.0) - 1.0) * k[n]) for n in LIMITS}
        JP = (J + (pen["torque"] + pen["speed"] + pen["current"])).tolist()
        rows = list(zip(("ratio", "factor", "penalties_C"), (lim["ratio"], lim["factor"], pen)))
        per = [[dict(zip(LIMITS, v)) for v in zip(*(d[n].tolist() for n in LIMITS))] for _, d in rows]
        arrays = (("time_s", t), ("theta", values[0]), ("theta_dot", values[1]), ("theta_ddot", values[2]), ("theta_dddot", values[3]),
                  ("theta0", inv["theta0"]), ("tau_static", inv["tau_static"]), ("tau_dynamic", inv["tau_dynamic"]), ("parts", inv["parts"]),
                  ("current", lim["current"]), ("battery_current", lim["battery_current"]), ("speed_limit", lim["speed_limit"]))
        out = []
        for c, (a, b, good, j, jp) in enumerate(zip(starts[:-1].tolist(), starts[1:].tolist(), ok.tolist(), J.tolist(), JP)):
            if not good:
                out.append(self.idm.evaluate(splines[c]))
                continue
            d = {name: x[a:b] for name, x in arrays}
            d["ratio"], d["factor"], d["penalties_C"] = per[0][c], per[1][c], per[2][c]
            d["charge_C"], d["charge_penalised_C"] = j, jp
            out.append(d)
        return out


def warm() -> float:
    """Compile every kernel of this module, :mod:`plir_twin.sim.batch_limits` and :mod:`plir_twin.trajectory.batch_spline` into numba's cache
    by evaluating one command of the default robot (``make install`` runs it once, so the test suite's workers and the
    demo load the kernels instead of compiling them each: about 15 s of CPU cold on the 2-core machine at load 8). Returns the CPU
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
