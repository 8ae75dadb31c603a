"""The ID model over arrays: every sample of every candidate of a generation in one call (issue 28, item 2).

:class:`BatchID` computes what :meth:`plir_twin.sim.dynamics.IDModel.inverse` computes with ``mj_inverse`` (Section
2.2.1; theta0 at its equilibrium, eq. 2.1; torques in N m) as a recursive Newton-Euler pass over numpy arrays of all
samples at once, read from the same compiled ``MjModel``; it agrees with ``mj_inverse`` to round-off. Vectors are
(3, N), rotations (3, 3, N). :meth:`BatchID.evaluate` is :meth:`IDModel.evaluate` (limits of eqs. 2.19-2.31, charges
of eqs. 2.33/4.3) for a list of splines. What is supported and the fallback: docs/trajectories.md#the-id-model-over-arrays-simbatch_dynamicspy.
"""

from __future__ import annotations

import mujoco
import numpy as np

from plir_twin import budget
from plir_twin.sim.dynamics import LIMITS, IDModel, Limits, penalised_charge, sample_times, speed_ratios, speed_scaling


class UnsupportedModel(ValueError):
    """The model has a joint type or a tree this pass does not cover."""


def _quat_mat(quat) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out.reshape(3, 3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of (3, N) arrays (or a (3, 1) column against (3, N))."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rot(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v of (3, 3, N) rotations and (3, N) or (3, 1) vectors: (3, N)."""
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def _rot_t(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v of (3, 3, N) rotations and (3, N) vectors: (3, N)."""
    return R[0] * v[0] + R[1] * v[1] + R[2] * v[2]


def _matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B of (3, 3, N) and (3, 3[, N]) stacks, summed in a fixed order (a sample's numbers do not depend on N)."""
    if B.ndim == 2:
        B = B[:, :, None]
    return A[:, 0, None] * B[0] + A[:, 1, None] * B[1] + A[:, 2, None] * B[2]


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (3, 3, N) about a unit ``axis`` (3,) by ``angle`` (N,) rad (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c1 = np.sin(angle), 1.0 - np.cos(angle)
    return np.eye(3)[:, :, None] + K[:, :, None] * s + (K @ K)[:, :, None] * c1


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
        if m.nq != m.nv or m.nv != m.njnt:
            raise UnsupportedModel("BatchID needs one hinge per degree of freedom")
        self.parent = m.body_parentid.copy()
        self.nbody = m.nbody
        self.jnt = np.full(m.nbody, -1)
        for j in range(m.njnt):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise UnsupportedModel(f"joint {m.joint(j).name}: only hinges are supported")
            b = m.jnt_bodyid[j]
            if self.jnt[b] >= 0:
                raise UnsupportedModel(f"body {m.body(b).name}: more than one joint")
            self.jnt[b] = j
        if any(self.parent[b] >= b for b in range(1, m.nbody)):
            raise UnsupportedModel("bodies must follow their parents")
        self.body_R = [_quat_mat(q) for q in m.body_quat]
        self.inertia_R = [_quat_mat(q) for q in m.body_iquat]
        self.gravity = m.opt.gravity.copy()
        self.site = m.site(idm.kin.config.ee_site).id
        self.site_body = int(m.site_bodyid[self.site])
        self.range = m.jnt_range.copy()
        self.limited = m.jnt_limited.astype(bool).copy()

    # ------------------------------------------------------------------ kinematics
    def _forward(self, qpos: np.ndarray) -> dict:
        """Body frames of every sample: ``qpos`` (nq, N). Positions (3, N) and rotations (3, 3, N) per body, as
        ``mj_kinematics`` computes them: ``xpos``, ``xmat``, ``xanchor`` (the joint's anchor; the body origin where it
        has none), ``xaxis`` (the joint's world axis), ``xipos``, ``ximat``."""
        m = self.model
        n = qpos.shape[1]
        xpos, xmat, anchor, axis, xipos, ximat = ([None] * self.nbody for _ in range(6))
        xpos[0], xmat[0] = np.zeros((3, n)), np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))
        anchor[0] = xpos[0]
        for b in range(1, self.nbody):
            p = self.parent[b]
            pos = xpos[p] + _rot(xmat[p], m.body_pos[b][:, None])
            R = _matmul(xmat[p], self.body_R[b])
            j = self.jnt[b]
            if j >= 0:
                anchor[b] = pos + _rot(R, m.jnt_pos[j][:, None])
                axis[b] = _rot(R, m.jnt_axis[j][:, None])
                R = _matmul(R, _axis_angle(m.jnt_axis[j], qpos[j] - m.qpos0[m.jnt_qposadr[j]]))
                pos = anchor[b] - _rot(R, m.jnt_pos[j][:, None])
            else:
                anchor[b] = pos
            xpos[b], xmat[b] = pos, R
            xipos[b] = pos + _rot(R, m.body_ipos[b][:, None])
            ximat[b] = _matmul(R, self.inertia_R[b])
        return {"xpos": xpos, "xmat": xmat, "anchor": anchor, "axis": axis, "xipos": xipos, "ximat": ximat}

    def equilibrium(self, q: np.ndarray) -> np.ndarray:
        """theta0 (N,) of eq. 2.1 for actuated angles ``q`` (4, N): the rotation about the line that brings the centre
        of mass, computed at theta0 = 0, under it (``atan2(y_c, -x_c)``, as :meth:`IDModel.inverse`)."""
        qpos = np.vstack([np.zeros(q.shape[1]), q])
        f = self._forward(qpos)
        mass = self.model.body_mass
        com = sum(mass[b] * f["xipos"][b] for b in range(1, self.nbody)) / mass.sum()
        return np.arctan2(com[1], -com[0])

    def limits_inactive(self, q: np.ndarray) -> np.ndarray:
        """(N,) True where no limited joint is outside its range (with its margin): where this pass is mj_inverse's."""
        m = self.model
        ok = np.ones(q.shape[1], bool)
        for j in range(1, m.njnt):
            if self.limited[j]:
                lo, hi = self.range[j]
                ok &= (q[j - 1] >= lo + m.jnt_margin[j]) & (q[j - 1] <= hi - m.jnt_margin[j])
        return ok

    # ------------------------------------------------------------------ dynamics
    def inverse(self, q, qd, qdd) -> dict:
        """:meth:`IDModel.inverse` of (N, 4) arrays: ``theta0`` (N,), ``tau_static``, ``tau_dynamic`` (N, 4; N m) and
        ``parts`` (N, 6, 3; m)."""
        q, qd, qdd = (np.asarray(a, float).T for a in (q, qd, qdd))
        n = q.shape[1]
        theta0 = self.equilibrium(q)
        zero = np.zeros((1, n))
        qpos, qvel, qacc = np.vstack([theta0[None], q]), np.vstack([zero, qd]), np.vstack([zero, qdd])
        f = self._forward(qpos)
        tau_dyn, tau_sta = self._newton_euler(f, qvel, qacc)
        m = self.model
        parts = np.zeros((n, 6, 3))
        jb = m.jnt_bodyid
        for k in range(1, 5):
            parts[:, k] = f["anchor"][jb[k]].T
        parts[:, 5] = (f["xpos"][self.site_body] + _rot(f["xmat"][self.site_body], m.site_pos[self.site][:, None])).T
        return {"theta0": theta0, "tau_static": np.ascontiguousarray(tau_sta[1:].T), "tau_dynamic": np.ascontiguousarray(tau_dyn[1:].T),
                "parts": parts}

    def _newton_euler(self, f: dict, qvel: np.ndarray, qacc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(nv, N) ``qfrc_inverse`` (gravity compensated: M qacc + C qvel, plus armature and damping) and
        ``qfrc_gravcomp``: velocities and accelerations outward from the root, forces and moments inward (Section 2.2.1's ID model; the
        moments about each joint's anchor, projected on its axis)."""
        m = self.model
        nb, n = self.nbody, qvel.shape[1]
        w, dw, acc = [np.zeros((3, n))] * nb, [np.zeros((3, n))] * nb, [np.zeros((3, n))] * nb  # at each body's anchor
        for b in range(1, nb):
            p, j = self.parent[b], self.jnt[b]
            r = f["anchor"][b] - f["anchor"][p]
            acc[b] = acc[p] + _cross(dw[p], r) + _cross(w[p], _cross(w[p], r))
            if j >= 0:
                spin = f["axis"][b] * qvel[j]
                w[b] = w[p] + spin
                dw[b] = dw[p] + f["axis"][b] * qacc[j] + _cross(w[p], spin)
            else:
                w[b], dw[b] = w[p], dw[p]
        force, moment = [np.zeros((3, n)) for _ in range(nb)], [np.zeros((3, n)) for _ in range(nb)]
        gforce, gmoment = [np.zeros((3, n)) for _ in range(nb)], [np.zeros((3, n)) for _ in range(nb)]
        tau, grav = np.zeros((m.nv, n)), np.zeros((m.nv, n))
        for b in range(nb - 1, 0, -1):
            c = f["xipos"][b] - f["anchor"][b]
            R = f["ximat"][b]
            inertia = m.body_inertia[b][:, None]
            mass = m.body_mass[b]
            fb = mass * (acc[b] + _cross(dw[b], c) + _cross(w[b], _cross(w[b], c)))
            Iw = _rot(R, inertia * _rot_t(R, w[b]))
            Idw = _rot(R, inertia * _rot_t(R, dw[b]))
            force[b] += fb
            moment[b] += Idw + _cross(w[b], Iw) + _cross(c, fb)
            g = (-mass * m.body_gravcomp[b]) * self.gravity[:, None]
            gforce[b] += g
            gmoment[b] += _cross(c, np.broadcast_to(g, (3, n)))
            j = self.jnt[b]
            if j >= 0:
                d = m.jnt_dofadr[j]
                tau[d] = (f["axis"][b] * moment[b]).sum(axis=0) + m.dof_armature[d] * qacc[d] + m.dof_damping[d] * qvel[d]
                grav[d] = (f["axis"][b] * gmoment[b]).sum(axis=0)
            p = self.parent[b]
            if p > 0:
                r = f["anchor"][b] - f["anchor"][p]
                force[p] += force[b]
                moment[p] += moment[b] + _cross(r, force[b])
                gforce[p] += gforce[b]
                gmoment[p] += gmoment[b] + _cross(r, gforce[b])
        return tau, grav

    # ------------------------------------------------------------------ evaluation
    def sample(self, splines) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """Every spline sampled on its own 15 ms grid (:func:`~plir_twin.sim.dynamics.sample_times`), stacked:
        (segment starts (C + 1,), [q, qd, qdd, jerk] each (N, 4), times from each spline's start (N,))."""
        times, arrays = [], [[], [], [], []]
        for s in splines:
            t0, t1 = float(s.t[0]), float(s.t[-1])
            budget.check_trajectory(t1 - t0, f"the ID model's trajectory ({(t1 - t0) / self.step_s:.4g} samples at {self.step_s:g} s)")
            t = sample_times(t1 - t0, self.step_s)
            ts = np.clip(t + t0, s.t[0], s.t[-1])
            for nu in range(4):
                arrays[nu].append(s(ts, nu))
            times.append(t)
        starts = np.concatenate([[0], np.cumsum([len(t) for t in times])])
        return starts, [np.concatenate(a) for a in arrays], np.concatenate(times)

    def evaluate(self, splines) -> list[dict]:
        """:meth:`IDModel.evaluate` of each spline, as one stacked computation (candidates whose samples put a limited
        joint past its range are evaluated by the :class:`IDModel` itself, see the module docstring)."""
        splines = list(splines)
        if not splines:
            return []
        starts, (q, qd, qdd, jerk), t = self.sample(splines)
        inv = self.inverse(q, qd, qdd)
        ok = np.logical_and.reduceat(self.limits_inactive(q.T), starts[:-1])
        lim = analyse_limits_batch(inv["tau_static"], inv["tau_dynamic"], qd, self.limits, starts)
        J = charges(t, lim["battery_current"], self.limits.component_current_A, starts)
        out = []
        for c, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
            if not ok[c]:
                out.append(self.idm.evaluate(splines[c]))
                continue
            factor = {k: float(lim["factor"][k][c]) for k in LIMITS}
            JP, pen = penalised_charge(float(J[c]), factor)
            out.append({
                "time_s": t[a:b], "theta": q[a:b], "theta_dot": qd[a:b], "theta_ddot": qdd[a:b], "theta_dddot": jerk[a:b],
                "theta0": inv["theta0"][a:b], "tau_static": inv["tau_static"][a:b], "tau_dynamic": inv["tau_dynamic"][a:b],
                "parts": inv["parts"][a:b], "ratio": {k: float(lim["ratio"][k][c]) for k in LIMITS}, "factor": factor,
                "current": lim["current"][a:b], "battery_current": lim["battery_current"][a:b], "speed_limit": lim["speed_limit"][a:b],
                "charge_C": float(J[c]), "charge_penalised_C": JP, "penalties_C": pen,
            })
        return out


def analyse_limits_batch(tau_static, tau_dynamic, theta_dot, limits: Limits, starts) -> dict:
    """:func:`plir_twin.sim.dynamics.analyse_limits` (the ID model's currents, eqs. 2.19, 2.21-2.31) of stacked
    candidates: arrays (N, joints), candidate c the rows ``starts[c]:starts[c + 1]``; ``ratio`` and ``factor`` hold
    (C,) arrays, the per-sample arrays stay stacked."""
    seg = np.asarray(starts[:-1])
    mx = lambda v: np.maximum.reduceat(v.max(axis=1) if v.ndim == 2 else v, seg)  # noqa: E731
    speed = np.abs(theta_dot)
    tau = tau_static + tau_dynamic
    current = limits.currents(tau)
    battery = current.sum(axis=1) + limits.component_current_A
    same = np.sign(tau_dynamic) * np.sign(tau_static) >= 0
    allowed = np.maximum(np.where(same, limits.torque_Nm - np.abs(tau_static), limits.torque_Nm + np.abs(tau_static)), 1e-9)
    ratio_torque = mx(np.abs(tau) / limits.torque_Nm)
    factor_torque = np.sqrt(mx(np.abs(tau_dynamic) / allowed))
    b = limits.speed_limit(current)
    rk, V = limits.gear * limits.motor_constant, limits.supply_voltage
    ratio_speed = mx(speed_ratios(speed, b))
    per = speed_scaling(speed, b, rk, V)
    ratio_current = mx(battery) / limits.peak_current_A
    return {
        "ratio": {"torque": ratio_torque, "speed": ratio_speed, "current": ratio_current},
        "factor": {"torque": factor_torque, "speed": mx(per), "current": np.sqrt(ratio_current)},
        "current": current, "battery_current": battery, "speed_limit": b,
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

