"""The on-board objective: a charge the robot's computer evaluates per candidate, ranking candidates as the closed loop does (issue 28).

The ID model (Section 2.2.1) sees neither the actuators' friction nor the PID's lag; on the closed loop a command the
robot cannot follow looks cheap inside its window (:mod:`plir_twin.sim.settle`). :class:`Onboard` predicts J, the
settled charge and the lag from the ID model's record of a candidate, per joint, without a rollout:

1. the current a perfect follower needs (:func:`plir_twin.sim.dynamics.tracking_currents_signed`, Tables A.1/A.2);
2. what the PID of Tables A.3/A.4 leaves (eq. 5.1): each joint a double integrator (rotor and link inertia) under the
   prefilter 40/(s + 40) and :class:`plir_twin.sim.control.PID`'s coefficients, as two linear filters over the window
   and the final hold;
3. the battery current sum_j |u_j| + I_C, the gripper centre's lag (J_ee e), and from them J (eq. 2.33) and the
   settled charge by :func:`plir_twin.sim.settle.settled_charge`'s rule.

It leaves out static friction and stick-slip, backlash, the drive's limits, the passive swing and the integrator's
limit (measured: docs/optimisation.md#the-on-board-objective-optimiseonboardpy).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.signal import lfilter

from plir_twin.model.twin import GRAVCOMP, Twin
from plir_twin.sim.control import PID, prefilter
from plir_twin.sim.dynamics import T_S, charge, tracking_currents_signed
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import settled_charge


@dataclass(frozen=True)
class Prediction:
    """The on-board objective's numbers for one candidate (charges in C, lag in m, times in s)."""

    charge_C: float  # predicted closed-loop J (eq. 2.33) over the command's window
    settled_C: float  # predicted settled charge (plir_twin.sim.settle's rule)
    lag_m: float  # predicted gripper-centre distance from the final waypoint at the window's end
    settle_s: float  # predicted time from the window's end to settled
    tracking_C: float  # the perfect-tracking charge (step 1 alone: J with |I_pt|)


def _poly(*factors) -> np.ndarray:
    out = np.array([1.0])
    for f in factors:
        out = np.convolve(out, f)
    return out


class Onboard:
    """The on-board objective of one manoeuvre (module docstring): built once per planned path from its Twin and the
    final joint angles ``q_final`` (4,) rad, then :meth:`predict` per candidate."""

    def __init__(self, twin: Twin, q_final, final_waypoint_m, post_hold_s: float | None = None):
        p = twin.params
        self.params, self.joints = p, list(twin.joints)
        self.period_s = float(p["simulation.control_period"])
        if abs(self.period_s - T_S) > 1e-12:
            raise ValueError(f"the on-board objective expects the ID model's {T_S} s samples as the controller's frames, got {self.period_s}")
        self.post_hold_s = float(p["protocol.post_hold"] if post_hold_s is None else post_hold_s)
        self.bandwidth = float(p["controller.prefilter_bandwidth"])
        self.I_C = float(p["battery.component_current"])
        self.q_final = np.asarray(q_final, float)
        self.final_waypoint = np.asarray(final_waypoint_m, float)
        self.jacobian = twin.kinematics.jacobian(self.q_final)[1]  # (3, 4) m/rad at the end pose
        gear = np.array([p[f"{j}.gear"] for j in self.joints])
        kphi = np.array([p[f"{j}.motor_constant"] for j in self.joints])
        self.J_eff = gear**2 * np.array([p[f"{j}.armature"] for j in self.joints]) + self._link_inertia(twin)
        pid = PID.from_params([p], self.joints)
        T = self.period_s
        self.filters = []  # per joint: (error numerator from I_pt, from e_f, common denominator, PID numerator, denominator)
        for j in range(len(self.joints)):
            g = kphi[j] * gear[j] / self.J_eff[j]
            Gn, Gd = g * T * T / 2.0 * np.array([0.0, 1.0, 1.0]), np.array([1.0, -2.0, 1.0])  # ZOH double integrator, A -> rad
            c0, c1, d1, gi, kp = (float(np.ravel(x)[j]) for x in (pid.c0, pid.c1, pid.d1, pid.gi, pid.kp))
            Cn = kp * _poly([c0, c1], [1.0 + gi, -1.0])  # rad -> A: kp L(z) (1 + gi / (1 - z^-1))
            Cd = _poly([1.0, d1], [1.0, -1.0])
            den = np.polyadd(_poly(Gd, Cd), _poly(Gn, Cn))
            if np.max(np.abs(np.roots(den))) >= 1.0:
                raise ValueError(f"the linearised loop of {self.joints[j]} is unstable (J_eff {self.J_eff[j]:.3g} kg m^2)")
            self.filters.append((_poly(Gn, Cd), _poly(Gn, Cn), den, Cn, Cd))

    def _link_inertia(self, twin: Twin) -> np.ndarray:
        """M_jj (kg m^2) of the actuated joints at the final pose (the rigid model's mass matrix, theta0 at equilibrium)."""
        m = twin.model(GRAVCOMP)
        d = mujoco.MjData(m)
        d.qpos[:] = twin.kinematics.full(self.q_final)
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        return np.diag(M)[1:5].copy()

    def signals(self, record: TrajectoryRecord) -> dict:
        """The predicted closed loop of an ID-model ``record`` at the controller's frames over its window and the final
        hold: ``time_s`` (K,), ``error`` (K, 4) rad, ``current`` (K, 4) A signed, ``battery`` (K,) A, ``ee`` (K, 3) m,
        ``window_s`` and the perfect-tracking current ``tracking`` (samples, 4) A."""
        t = np.asarray(record.time_s, float)
        ipt = tracking_currents_signed(record.tau_static + record.tau_dynamic, record.theta_dot, record.theta_ddot, self.params, self.joints)
        on_grid = np.abs(t / self.period_s - np.round(t / self.period_s)) < 1e-6
        n_hold = int(round(self.post_hold_s / self.period_s))
        hold = lambda x: np.vstack([x[on_grid], np.repeat(x[-1:], n_hold + (0 if on_grid[-1] else 1), axis=0)])  # noqa: E731
        ref, amps = hold(record.theta), hold(ipt)
        K = len(ref)
        time_s = np.arange(K) * self.period_s
        ef = ref - prefilter(ref, self.bandwidth, self.period_s)
        d_amps = amps - amps[0]
        e, u = np.empty_like(ref), np.empty_like(ref)
        for j, (bI, bf, den, Cn, Cd) in enumerate(self.filters):
            e[:, j] = lfilter(bI, den, d_amps[:, j]) + lfilter(bf, den, ef[:, j])
            u[:, j] = amps[0, j] + lfilter(Cn, Cd, e[:, j] - ef[:, j])
        path = np.vstack([record.ee_path[on_grid], np.repeat(self.final_waypoint[None], K - int(on_grid.sum()), axis=0)])
        ee = path - e @ self.jacobian.T
        return {"time_s": time_s, "error": e, "current": u, "battery": np.abs(u).sum(axis=1) + self.I_C, "ee": ee,
                "window_s": (0.0, float(t[-1])), "tracking": ipt, "reference": ref}

    def predict(self, record: TrajectoryRecord) -> Prediction:
        """The on-board objective of one candidate's ID-model record (module docstring)."""
        s = self.signals(record)
        tb = s["window_s"][1]
        st = settled_charge(s["time_s"], s["battery"], s["ee"], self.final_waypoint, s["reference"] - s["error"], self.q_final,
                            s["window_s"], self.I_C)
        J = charge(s["time_s"], s["battery"], self.I_C, (0.0, tb))
        t = np.asarray(record.time_s, float)
        pt = charge(t, np.abs(s["tracking"]).sum(axis=1) + self.I_C, self.I_C)
        return Prediction(J, st.charge_C, st.lag_m, st.time_s, pt)

