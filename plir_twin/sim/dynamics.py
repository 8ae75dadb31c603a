"""The inverse-dynamics (ID) model, the robot's limits, time scaling and the charge cost.

Section 2.2.1: joint torques from the rigid-body model (MuJoCo's RNEA through ``mj_inverse``)
with friction, backlash and motor inertia ignored, as the dissertation's ID model. The
trajectory is sampled at T = 15 ms (Section 2.4). The passive line rotation theta0 follows
its static equilibrium (eq. 2.1) at every sample and does not swing (the dissertation's
assumption, Section 2.1.1).

Limits (Section 2.3.4): torque (eq. 2.19, the configuration-dependent dynamic limit),
speed (eqs. 2.21-2.30, from the supply voltage and the current the torque draws) and
battery peak current (eq. 2.31). Cost (Section 2.6.2): J (eq. 2.33) and J^P (eq. 4.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from plir_twin import budget
from plir_twin.model.actuator import TORQUE_TERMS, TRACKING_REST_RAD_S, Actuators  # noqa: F401 (TRACKING_REST_RAD_S re-exported)
from plir_twin.model.twin import GRAVCOMP, GRAVCOMP_ARMATURE, Twin, as_twin
from plir_twin.params import Params

T_S = 0.015  # trajectory solver and controller time step (Section 2.4)
PENALTY_TORQUE_C = 160.0  # k_tau, Section 4.2.1
PENALTY_SPEED_C = 160.0  # k_omega
PENALTY_CURRENT_C = 10.0  # k_I
LIMITS = ("torque", "speed", "current")
#: A charge beyond this is not a result but a symptom (interval times the robot cannot follow, a diverged
#: rollout): about 30 times the charge of a 10 Ah battery, a hundred thousand times a manoeuvre's few coulombs.
MAX_CHARGE_C = 1e6
#: The speed ratio reported where eq. 2.21's speed limit (V_max - I R) / (r k_phi) is zero or negative while the joint
#: moves, or negative at rest: the armature current is at or above the stall current V_max / R, no speed is within the
#: limit and |omega| / b is no ratio (the old 1e-9 floor on b read 1e9-5e10). Every speed ratio is capped here, so a
#: ratio this large means "above stall current" (:func:`above_stall_current`) and a finite one below it is |omega| / b.
#: The speed's time-scaling factor (eq. 2.29), and with it J^P's penalty (eq. 4.3), does not use the ratio.
SPEED_RATIO_ABOVE_STALL = 1e6


def sample_times(duration_s: float, step_s: float = T_S) -> np.ndarray:
    """0, T, 2T, ... and the final time: the trapezoid grid of eq. 2.33 (the last step may be shorter)."""
    n = int(math.floor(duration_s / step_s + 1e-9))
    t = np.arange(n + 1) * step_s
    if duration_s - t[-1] > 1e-9:
        t = np.append(t, duration_s)
    return t


@dataclass(frozen=True)
class Limits:
    """Per-joint actuator data (chain order) and battery data used by the limit checks."""

    torque_Nm: np.ndarray
    motor_constant: np.ndarray
    gear: np.ndarray
    resistance: np.ndarray
    supply_voltage: np.ndarray
    peak_current_A: float
    component_current_A: float

    @classmethod
    def from_params(cls, params: Params, joints) -> "Limits":
        get = lambda key: np.array([params[f"{j}.{key}"] for j in joints])  # noqa: E731
        return cls(
            torque_Nm=get("torque_limit"),
            motor_constant=get("motor_constant"),
            gear=get("gear"),
            resistance=get("resistance"),
            supply_voltage=get("supply_voltage"),
            peak_current_A=params["battery.peak_current"],
            component_current_A=params["battery.component_current"],
        )

    def currents(self, torque: np.ndarray) -> np.ndarray:
        """Actuator currents |tau| / (k_phi r) (eq. 2.22 through the gearbox), A."""
        return np.abs(torque) / (self.motor_constant * self.gear)

    def speed_limit(self, current: np.ndarray) -> np.ndarray:
        """Joint speed limit (V_max - I R) / (r k_phi) at the given current (eq. 2.21), rad/s (a negative,
        braking, current gives a limit above the no-load speed)."""
        return (self.supply_voltage - current * self.resistance) / (self.gear * self.motor_constant)


def speed_scaling(speed, b, rk, V):
    """The speed limit's scaling factor per sample (eqs. 2.21-2.30): a = |omega| the speed, b the limit at the current
    drawn, rk = r k_phi, V the supply; c from eq. 2.29, and a / c (0 at rest)."""
    A = V - b * rk  # = I_b R: >= 0 while the motor drives; <= 0 (braking, or no current) takes c = V / (r k_phi) below
    a2 = speed**2
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt((a2 * rk) ** 2 + 4.0 * A * a2 * V)
        c_quad = (-a2 * rk + disc) / (2.0 * A)
    # no current: c = b = V / (r k_phi); braking (A < 0) takes the same root, which tends to V / (r k_phi) as
    # A -> 0, and where it has none (the speed stays under the limit at any scaling) c = b
    c = np.where(np.abs(A) <= 1e-12, V / rk, np.where((A > 0) | (disc >= 0), c_quad, np.maximum(b, 1e-9)))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(speed > 0, speed / c, 0.0)


def speed_ratios(speed, b) -> np.ndarray:
    """The speed ratio |omega| / b per sample (eq. 2.21; ``speed`` = |omega| and ``b`` the limit at the current drawn,
    rad/s, any shape), :data:`SPEED_RATIO_ABOVE_STALL` where the current is at or above the stall current (b <= 0 while
    moving, b < 0 at rest) and at most that everywhere; 0 at rest below stall."""
    speed = np.asarray(speed, float)
    b = np.asarray(b, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(b > 0.0, speed / np.where(b > 0.0, b, 1.0), np.where((speed > 0.0) | (b < 0.0), np.inf, 0.0))
    return np.minimum(r, SPEED_RATIO_ABOVE_STALL)


def above_stall_current(limit_ratio: dict) -> bool:
    """Whether a record's ``limit_ratio`` says the armature current reached the stall current V_max / R (the speed
    ratio is then :data:`SPEED_RATIO_ABOVE_STALL`, not a ratio)."""
    return float(limit_ratio.get("speed", 0.0)) >= SPEED_RATIO_ABOVE_STALL


def analyse_limits(tau_static, tau_dynamic, theta_dot, limits: Limits, current=None, current_along=None, battery=None) -> dict:
    """Limit ratios (peak value / limit) and the time-scaling factors 1/lambda of each limit.

    Arrays are (samples, joints). Factors below 1 mean the trajectory could be shortened.
    ``current``: the actuator currents where a model knows them (the closed loop's armature
    currents); by default they follow from the torque, |tau| / (k_phi r) (the ID model).
    ``current_along``: the armature current signed in the direction of the motion ``theta_dot``
    (positive when the motor drives it, negative when it brakes); eq. 2.21's IR drop then uses
    it, V = r k_phi |omega| + I R, so a braking current raises the speed limit instead of lowering it.
    By default (the ID model, the dissertation's eq. 2.21) the drop uses |I|. ``battery``: the battery current
    (samples,) ``current.sum(axis=1) + I_C`` where the caller has it (the closed loop's record), else computed here.
    Returns ``ratio`` and ``factor`` dicts keyed by torque/speed/current, the actuator and
    battery currents, and the speed limit per sample. The speed ratio is capped at :data:`SPEED_RATIO_ABOVE_STALL`,
    which it reads where the current is at or above the stall current (:func:`speed_ratios`).
    """
    tau_static = np.asarray(tau_static, float)
    tau_dynamic = np.asarray(tau_dynamic, float)
    speed = np.abs(np.asarray(theta_dot, float))
    tau = tau_static + tau_dynamic
    current = limits.currents(tau) if current is None else np.abs(np.asarray(current, float))
    battery = current.sum(axis=1) + limits.component_current_A if battery is None else np.asarray(battery, float)

    # torque: |tau_static + tau_dynamic| <= tau_limit; the dynamic limit is tau_limit - tau_static
    # in the direction the dynamic torque acts (eq. 2.19)
    same = np.sign(tau_dynamic) * np.sign(tau_static) >= 0
    allowed = np.where(same, limits.torque_Nm - np.abs(tau_static), limits.torque_Nm + np.abs(tau_static))
    allowed = np.maximum(allowed, 1e-9)
    ratio_torque = float(np.max(np.abs(tau) / limits.torque_Nm))
    factor_torque = float(np.sqrt(np.max(np.abs(tau_dynamic) / allowed)))

    # speed (eqs. 2.21-2.30): a = |omega|, b = limit at the current drawn; c from eq. 2.29
    b = limits.speed_limit(current if current_along is None else np.asarray(current_along, float))
    rk = limits.gear * limits.motor_constant
    V = limits.supply_voltage
    ratio_speed = float(np.max(speed_ratios(speed, b)))
    per = speed_scaling(speed, b, rk, V)
    factor_speed = float(np.max(per))

    # battery peak current (eq. 2.31)
    ratio_current = float(np.max(battery) / limits.peak_current_A)
    factor_current = math.sqrt(ratio_current)
    return {
        "ratio": {"torque": ratio_torque, "speed": ratio_speed, "current": ratio_current},
        "factor": {"torque": factor_torque, "speed": factor_speed, "current": factor_current},
        "current": current,
        "battery_current": battery,
        "speed_limit": b,
    }


def charge(time_s, battery_current_A, component_current_A: float, window: tuple[float, float] | None = None) -> float:
    """J of eq. 2.33: trapezoid rule on the actuator currents plus I_C over the duration (C).

    ``battery_current_A`` includes I_C; it is removed before the trapezoid rule and added
    back as I_C times the duration, which is the same for a uniform grid. ``window`` = (ta, tb)
    restricts J to part of the time grid (linear interpolation at its ends), e.g. the trajectory
    inside a closed loop's protocol holds.
    """
    t = np.asarray(time_s, float)
    i = np.asarray(battery_current_A, float)
    if window is not None:
        ta, tb = window
        tt = np.concatenate(([ta], t[(t > ta) & (t < tb)], [tb]))
        t, i = tt, np.interp(tt, t, i)
    area = _trapezoid(i - component_current_A, t) if i.ndim == t.ndim == 1 else np.trapezoid(i - component_current_A, t)
    return float(area + component_current_A * (t[-1] - t[0]))


def _trapezoid(y: np.ndarray, x: np.ndarray):
    """``np.trapezoid(y, x)`` of 1-D float arrays: its operations in its order (the steps, the mean of neighbouring
    samples times them, their sum), without its argument handling."""
    d = x[1:] - x[:-1]
    return np.add.reduce(d * (y[1:] + y[:-1]) / 2.0)


#: The actuator terms of :func:`tracking_currents`, in the order they are added (plir_twin.model.actuator).
TRACKING_TERMS = TORQUE_TERMS


def tracking_currents(tau, theta_dot, theta_ddot, params: Params, joints, terms=TRACKING_TERMS) -> np.ndarray:
    """Armature currents (samples, joints) of a robot that follows the motion exactly with Appendix A's actuators.

    The motor's torque balance, motor side (Tables A.1/A.2; theta_m = r theta):
    k_phi I = tau / r (``load``: the link-side torque, the ID model's) + tau_C sgn(theta_dot) (``coulomb``, 0 at rest)
    + B r theta_dot (``viscous``) + J_m r theta_ddot (``rotor``: the armature's inertia), each term only where named in
    ``terms`` (the terms are :meth:`plir_twin.model.actuator.Actuators.motor_torque`); the magnitude is returned. With
    ``("load",)`` it is the ID model's current |tau| / (k_phi r) (eq. 2.22).
    No controller, no lag, no backlash and no static friction above the Coulomb level: what the command costs on
    Appendix A's actuators when tracked perfectly (:mod:`experiments/perfect_tracking.py` sets it beside the
    dissertation's Simulink numbers)."""
    unknown = set(terms) - set(TRACKING_TERMS)
    if unknown:
        raise ValueError(f"tracking_currents: unknown terms {sorted(unknown)}; known: {', '.join(TRACKING_TERMS)}")
    tau = np.asarray(tau, float)
    w = np.asarray(theta_dot, float)
    a = np.asarray(theta_ddot, float)
    actuators = Actuators.of(params, joints)
    motor = np.zeros_like(w)
    for term in TRACKING_TERMS:
        if term in terms:
            motor = motor + actuators.motor_torque(term, tau, w, a)
    return actuators.current(motor)


def tracking_currents_signed(tau, theta_dot, theta_ddot, params: Params, joints, terms=TRACKING_TERMS, bearing: bool = True) -> np.ndarray:
    """The armature currents (samples, joints) of :func:`tracking_currents`, signed (A: positive where the motor drives
    the joint forwards), and with ``bearing`` the output bearing's Coulomb friction tau_L sgn(theta_dot) / r (link side
    to motor side; :func:`plir_twin.model.actuator.link_friction_torque`) on top: the current command a controller
    must produce to follow the motion exactly (:mod:`plir_twin.optimise.onboard`)."""
    unknown = set(terms) - set(TRACKING_TERMS)
    if unknown:
        raise ValueError(f"tracking_currents_signed: unknown terms {sorted(unknown)}; known: {', '.join(TRACKING_TERMS)}")
    tau, w, a = (np.asarray(x, float) for x in (tau, theta_dot, theta_ddot))
    actuators = Actuators.of(params, joints)
    motor = np.zeros_like(w)
    for term in TRACKING_TERMS:
        if term in terms:
            motor = motor + actuators.motor_torque(term, tau, w, a)
    if bearing:
        motor = motor + actuators.link_friction_torque(w) / actuators.column("gear")
    return motor / actuators.column("motor_constant")


def tracking_total(record, params: Params, terms=TRACKING_TERMS) -> np.ndarray:
    """The total actuator current (samples,) of :func:`tracking_currents` along the ID model's ``record``."""
    return tracking_currents(record.tau_static + record.tau_dynamic, record.theta_dot, record.theta_ddot, params, record.joints, terms).sum(axis=1)


def tracking_charge(record, params: Params, terms=TRACKING_TERMS, total=None) -> float:
    """J (eq. 2.33, I_C included) of the ID model's ``record`` with :func:`tracking_currents` of ``terms`` for its
    actuator currents: what its command costs on Appendix A's actuators when tracked perfectly. ``total``: the
    :func:`tracking_total` of those terms when the caller already has it."""
    ic = params["battery.component_current"]
    return charge(record.time_s, (tracking_total(record, params, terms) if total is None else total) + ic, ic)


def penalised_charge(J: float, factors: dict) -> tuple[float, dict]:
    """J^P of eq. 4.3: J plus (1/lambda - 1) k for each violated limit (factor 1 if not violated)."""
    k = {"torque": PENALTY_TORQUE_C, "speed": PENALTY_SPEED_C, "current": PENALTY_CURRENT_C}
    pen = {name: (max(factors[name], 1.0) - 1.0) * k[name] for name in LIMITS}
    return J + sum(pen.values()), pen


class IDModel:
    """The inverse-dynamics model of one configuration."""

    name = "id"

    def __init__(self, params: Params | Twin | None = None, gripper: str = "front", step_s: float = T_S, include_armature: bool = False):
        """On a Twin (``params`` a :class:`~plir_twin.model.twin.Twin`; :func:`id_model` keeps one per Twin and thread),
        else on a new Twin of ``params`` and ``gripper``. ``include_armature``: add the motors' reflected inertia (the
        dissertation's ID model has none)."""
        twin = params if isinstance(params, Twin) else Twin(params, gripper)
        self.twin = twin
        self.params = twin.params
        self.kin = twin.kinematics
        self.config = twin.config
        self.joints = twin.joints
        self.model = twin.model(GRAVCOMP_ARMATURE if include_armature else GRAVCOMP)
        self.data = mujoco.MjData(self.model)
        self.limits = Limits.from_params(self.params, self.joints)
        self.step_s = step_s
        m = self.model
        self._jnt = [m.joint("line_rotation").id] + [m.joint(n).id for n in self.joints]
        if self._jnt != [0, 1, 2, 3, 4]:
            raise RuntimeError("the ID model expects the line rotation and theta1..theta4 as joints 0..4")
        self._site = m.site(self.config.ee_site).id
        self._batch = None  # the vectorised pass of evaluate_many, made on first use

    def inverse(self, q, qd, qdd) -> dict:
        """Torques and part positions along sampled joint trajectories (samples, 4).

        Returns ``theta0``, ``tau_static``, ``tau_dynamic`` (N m, chain order) and ``parts``
        (samples, 6, 3): attached gripper, joint anchors theta1..theta4, detached gripper.
        """
        m, d = self.model, self.data
        n = len(q)
        # every sample's whole output arrays are copied as they are and sliced once after the loops (the same numbers
        # as slicing per sample, with less work per sample: these loops are the ID model's cost)
        frc_inv = np.empty((n, m.nv))
        frc_grav = np.empty((n, m.nv))
        anchor = np.empty((n, m.njnt, 3))
        site_pos = np.empty((n, m.nsite, 3))
        xipos_0 = np.empty((n, m.nbody, 3))
        qpos = np.column_stack([np.zeros(n), q])
        qvel = np.column_stack([np.zeros(n), qd])
        qacc = np.column_stack([np.zeros(n), qdd])
        dq, dv, da, xipos = d.qpos, d.qvel, d.qacc, d.xipos
        d_inv, d_grav, d_anchor, d_site = d.qfrc_inverse, d.qfrc_gravcomp, d.xanchor, d.site_xpos
        kinematics, inverse = mujoco.mj_kinematics, mujoco.mj_inverse
        for i in range(n):  # the bodies' centres of mass at theta0 = 0
            dq[:] = qpos[i]
            kinematics(m, d)
            xipos_0[i] = xipos
        # eq. 2.1: theta0 brings the centre of mass (computed at theta0 = 0) under the line: ``mass @ xipos`` of every
        # sample in one matmul (the same numbers as one sample at a time), then math.atan2 per sample (numpy's
        # arctan2 differs from it in the last bit; tests/test_dynamics.py compares both with the one-at-a-time loop)
        mass = m.body_mass
        com = np.matmul(mass, xipos_0) / mass.sum()
        atan2 = math.atan2
        qpos[:, 0] = theta0 = np.array([atan2(y, x) for y, x in zip(com[:, 1].tolist(), (-com[:, 0]).tolist())])
        for i in range(n):
            dq[:] = qpos[i]
            dv[:] = qvel[i]
            da[:] = qacc[i]
            inverse(m, d)
            frc_inv[i] = d_inv
            frc_grav[i] = d_grav
            anchor[i] = d_anchor
            site_pos[i] = d_site
        parts = np.zeros((n, 6, 3))  # the attached gripper's centre is the origin of the line frame
        parts[:, 1:5] = anchor[:, 1:5]
        parts[:, 5] = site_pos[:, self._site]
        tau_dyn, tau_sta = np.ascontiguousarray(frc_inv[:, 1:]), np.ascontiguousarray(frc_grav[:, 1:])
        return {"theta0": theta0, "tau_static": tau_sta, "tau_dynamic": tau_dyn, "parts": parts}

    def evaluate_many(self, splines) -> list[dict]:
        """:meth:`evaluate` of every spline in one vectorised call (:class:`plir_twin.sim.batch_dynamics.BatchID`: the
        same numbers to round-off, 1e-9 relative)."""
        if self._batch is None:
            from plir_twin.sim.batch_dynamics import BatchID

            self._batch = BatchID(self)
        return self._batch.evaluate(splines)

    def evaluate(self, spline) -> dict:
        """Sample a spline (its knot span is the trajectory) and run the ID model and the limit checks."""
        from plir_twin.trajectory.spline import evaluate as eval_spline

        t0, t1 = float(spline.t[0]), float(spline.t[-1])
        budget.check_trajectory(t1 - t0, f"the ID model's trajectory ({(t1 - t0) / self.step_s:.4g} samples at {self.step_s:g} s)")
        t = sample_times(t1 - t0, self.step_s) + t0
        q, qd, qdd, jerk = eval_spline(spline, t, 3)
        inv = self.inverse(q, qd, qdd)
        lim = analyse_limits(inv["tau_static"], inv["tau_dynamic"], qd, self.limits)
        J = charge(t, lim["battery_current"], self.limits.component_current_A)
        JP, pen = penalised_charge(J, lim["factor"])
        return {
            "time_s": t - t0,
            "theta": q,
            "theta_dot": qd,
            "theta_ddot": qdd,
            "theta_dddot": jerk,
            **inv,
            **lim,
            "charge_C": J,
            "charge_penalised_C": JP,
            "penalties_C": pen,
        }


def id_model(twin, gripper: str | None = None) -> IDModel:
    """The ID model of a :class:`~plir_twin.model.twin.Twin` (one per Twin and thread). ``twin`` may also be a
    Params (or None) with ``gripper``: a new Twin is built then, so pass a Twin to reuse its compiled models."""
    t = twin if isinstance(twin, Twin) and gripper is None else as_twin(twin, gripper if gripper is not None else "front")
    return t.local("id_model", lambda: IDModel(t))
