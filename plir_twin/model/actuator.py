"""One joint's actuator: the dcmotor with its LuGre friction, the gearbox with its backlash, the output bearing's friction.

Every formula of the friction and drive model is here, and everything that needs one calls this module: the MJCF
dcmotor (:meth:`Actuator.set_dcmotor`: MuJoCo's ``dcmotor`` with LuGre friction, Section 5.3.1's current drive, the
bristle damping of :func:`bristle_damping`, the ``ctrlrange``), the steady friction torques of the perfect-tracking
currents (:meth:`Actuators.motor_torque`, :func:`plir_twin.sim.dynamics.tracking_currents`), the output bearing's
friction in the closed loop's torque check (:func:`link_friction_torque`, :func:`plir_twin.sim.torques.frame_mean_torques`),
the friction and backlash numbers of the control design's linear plant (:func:`plir_twin.identify.design.actuator_model`)
and the parameters identification may fit (:data:`FITTABLE`). Changing the friction model is a change to this module.

Units: Tables A.1/A.2, motor side (N m, N m s/rad, kg m^2, rad/s of the rotor) unless a name says link side; the
gear ratio ``r`` maps a link angle theta to the rotor's theta_m = r theta. Backlash is link side (rad, the whole gap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from plir_twin.model.mjs import rnd, rnds
from plir_twin.params import Params

#: The actuator's parameters (overlay keys ``JOINT.NAME``) that identification can fit from logs (plir_twin.identify.fit).
FITTABLE = (
    "static_friction", "coulomb_friction", "viscous_friction", "backlash", "backlash_damping", "link_friction",
    "motor_constant", "resistance", "supply_voltage", "armature", "lugre_stiffness", "stribeck_velocity",
)
#: The bristle damping's share of the rotor's deadbeat damping J/dt on a reversal (:func:`bristle_damping`).
BRISTLE_REVERSAL_SHARE = 0.75
#: the friction ratio r = F_S / F_C the cap is taken at for every ratio up to it (Table A.1's is 0.04 / 0.0171 = 2.34):
#: sigma1 then does not depend on the friction levels themselves, so a fit of them sees no damping move with them (a
#: ratio-dependent sigma1 left the pattern search of a noise-free friction log in a local minimum 2.9% off the truth)
BRISTLE_REFERENCE_RATIO = 4.0
#: Below this link speed (rad/s) a joint counts as at rest in the perfect-tracking currents: no Coulomb term.
TRACKING_REST_RAD_S = 1e-4
#: Below this link speed (rad/s) the output bearing's friction counts as static in the closed loop's torque check.
LINK_REST_RAD_S = 1e-3
#: The motor-side torque terms of :meth:`Actuators.motor_torque`, in the order the perfect-tracking currents add them.
TORQUE_TERMS = ("load", "coulomb", "viscous", "rotor")


def bristle_damping(ap: dict[str, float], timestep: float) -> float:
    """The LuGre micro-damping sigma1 (N m s/rad, motor side) of one actuator at physics step ``timestep`` (s).

    Critically damped bristles, sigma1 = 2 sqrt(sigma0 J), as far as the explicit step allows. MuJoCo's
    dcmotor integrates the bristle deflection z exactly over a step, but applies -sigma1 dz/dt explicitly,
    with dz/dt = v - sigma0 |v| z / g(v) and g(v) = F_C + (F_S - F_C) exp(-(v/v_S)^2). On a reversal while
    sliding, z still holds the last direction's -g_max/sigma0, so dz/dt = v (1 + g_max/g(v)): the bristles
    act as a damper of sigma1 (1 + r) on the rotor, r = max(F_C, F_S) / min(F_C, F_S), and an explicit step
    damps a damper c on an inertia J only while c dt / J < 2. With the gap open the rotor J (``armature``)
    alone carries it; the old choice sigma1 = 2 sqrt(sigma0 J) with sigma0 = J (0.5/dt)^2 put the equal-level
    reversal (r = 1) exactly on that limit (2 sigma1 dt / J = 2), so a command reversing every step (MuJoCo
    Menagerie's control noise) grew without bound, and with F_C or F_S at 0 (r infinite) every reversal did.
    The cap keeps the reversal damping at most :data:`BRISTLE_REVERSAL_SHARE` x 2 J/dt, taken at the larger of r and
    :data:`BRISTLE_REFERENCE_RATIO`: sigma1 = min(2 sqrt(sigma0 J), 2 share J / (dt (1 + max(r, r_ref)))), 0 where one
    friction level is 0 (so sigma1 is one value for every ratio up to r_ref, and falls as 1 / (1 + r) beyond it).
    """
    J, s0 = ap["armature"], ap["lugre_stiffness"]
    lo, hi = sorted((ap["coulomb_friction"], ap["static_friction"]))
    if lo <= 0.0:
        return 0.0
    r = max(hi / lo, BRISTLE_REFERENCE_RATIO)
    return min(2.0 * math.sqrt(s0 * J), 2.0 * BRISTLE_REVERSAL_SHARE * J / (timestep * (1.0 + r)))


def link_friction_torque(link_friction, link_velocity) -> np.ndarray:
    """The output bearing's Coulomb friction as a link-side torque (N m), ``link_friction * sign(v)`` with ``v`` taken
    as 0 within :data:`LINK_REST_RAD_S`; ``link_friction`` (joints,) N m, ``link_velocity`` (..., joints) rad/s.
    Its sign is the load's: the torque the gear mesh must add to move the link against the bearing."""
    v = np.asarray(link_velocity)
    return np.asarray(link_friction) * np.sign(np.where(np.abs(v) > LINK_REST_RAD_S, v, 0.0))


@dataclass(frozen=True)
class Actuator:
    """The actuator of one joint (Table A.1 for the gripper and arm joints, A.2 for the core), motor side.

    ``motor_constant`` k_phi (N m/A), ``resistance`` R (ohm), ``inductance`` L (H), ``supply_voltage`` V_max (V),
    ``gear`` r, ``armature`` the rotor's inertia J (kg m^2), ``viscous_friction`` B (N m s/rad), ``coulomb_friction``
    and ``static_friction`` the LuGre levels F_C, F_S (N m), ``stribeck_velocity`` v_S and ``lugre_stiffness`` sigma0
    (rad/s, N m/rad), ``backlash`` the whole gap (rad, link side; 0 is the rigid gear), ``backlash_damping`` inside the
    gap (N m s/rad, link side), ``link_friction`` the output bearing's Coulomb friction (N m, link side), ``timestep``
    the physics step (s) the bristle damping is capped for.
    """

    name: str
    motor_constant: float
    resistance: float
    inductance: float
    supply_voltage: float
    gear: float
    armature: float
    viscous_friction: float
    coulomb_friction: float
    static_friction: float
    stribeck_velocity: float
    lugre_stiffness: float
    backlash: float
    backlash_damping: float
    link_friction: float
    timestep: float

    @classmethod
    def of(cls, params: Params | None, joint: str) -> "Actuator":
        """The actuator of ``joint`` (a physical joint name: gripper, rear_arm, core, front_arm) in ``params``."""
        p = params if params is not None else Params()
        ap = p.actuator(joint)
        keys = [f.name for f in fields(cls) if f.name not in ("name", "timestep")]
        return cls(name=joint, timestep=p["simulation.timestep"], **{k: ap[k] for k in keys})

    def values(self) -> dict[str, float]:
        """The parameters as a dict (the names of :data:`plir_twin.params` overlay keys)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("name", "timestep")}

    # ------------------------------------------------------------------ the MJCF dcmotor
    @property
    def has_gap(self) -> bool:
        """Whether the joint has a backlash hinge: ``backlash = 0`` (at the model's digits) is the rigid gear, none."""
        return rnd(self.backlash) > 0.0

    @property
    def bristle_damping(self) -> float:
        """The LuGre micro-damping sigma1 (N m s/rad, motor side) at :attr:`timestep` (:func:`bristle_damping`)."""
        return bristle_damping(self.values(), self.timestep)

    @property
    def ctrl_limit(self) -> float:
        """The dcmotor's ``ctrlrange`` half width (N m, motor side: ctrl is k_phi I_cmd): 2 k_phi V_max / R, twice the
        stall torque. The driver delivers at most (V_max + k_phi |omega|) / R of current, twice the stall current
        V_max / R while braking from no-load speed; beyond this its voltage is clamped at V_max anyway below no-load
        speed, so the range changes no rollout (models/README.md gives what the PID path commands)."""
        return 2.0 * rnd(self.motor_constant) * rnd(self.supply_voltage) / rnd(self.resistance)

    def lugre(self) -> list[float]:
        """dcmotor's ``lugre`` = sigma0, sigma1, F_C, F_S, v_S; all 0 (LuGre off) without dry friction (its bristle law
        divides by the friction level)."""
        if self.static_friction == 0.0 and self.coulomb_friction == 0.0:
            return [0.0] * 5
        return rnds(self.lugre_stiffness, self.bristle_damping, self.coulomb_friction, self.static_friction, self.stribeck_velocity)

    def set_dcmotor(self, act: mujoco.MjsActuator, ctrlrange: bool = True) -> None:
        """Make ``act`` (an actuator or a default class's) this dcmotor (motor side, Table A.1/A.2 units).

        Input ``ff``: the motor torque k_phi * I_cmd (the on-board controller's current command as a torque
        feedforward); ``controller = 0 0 0 0 0 V_max``: the driver compensates back-EMF and clamps at the supply
        voltage, the inner current loop with saturation (Section 5.3.1). Friction (damping, LuGre) is motor side,
        with the bristle damping of :func:`bristle_damping`. ``ctrlrange``: limit ctrl to +-:attr:`ctrl_limit`.
        """
        act.set_to_dcmotor(
            motorconst=[rnd(self.motor_constant), 0.0],
            resistance=rnd(self.resistance),
            inductance=[rnd(self.inductance), 0.0],
            controller=[0.0, 0.0, 0.0, 0.0, 0.0, rnd(self.supply_voltage)],
            lugre=self.lugre(),
            ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_FF),
        )
        act.gear[0] = rnd(self.gear)
        act.armature = rnd(self.armature)
        act.damping[0] = rnd(self.viscous_friction)
        if ctrlrange:
            act.ctrlrange = [-self.ctrl_limit, self.ctrl_limit]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    # ------------------------------------------------------------------ the linear plant (link side)
    @property
    def torque_constant(self) -> float:
        """k_t = k_phi r (N m/A, link side)."""
        return self.motor_constant * self.gear

    @property
    def reflected_armature(self) -> float:
        """J r^2 (kg m^2, link side)."""
        return self.armature * self.gear**2

    @property
    def reflected_damping(self) -> float:
        """B r^2 (N m s/rad, link side)."""
        return self.viscous_friction * self.gear**2

    @property
    def current_lag_s(self) -> float:
        """The electrical time constant L/R (s)."""
        return self.inductance / self.resistance

    @property
    def motor_coulomb_link(self) -> float:
        """The motor's Coulomb friction through the gear, F_C r (N m, link side)."""
        return self.coulomb_friction * self.gear

    @property
    def coulomb_link(self) -> float:
        """All Coulomb friction at the link: F_C r plus the output bearing's ``link_friction`` (N m)."""
        return self.coulomb_friction * self.gear + self.link_friction


class Actuators(tuple):
    """The actuators of several joints (a tuple of :class:`Actuator`), their numbers as arrays (joints,)."""

    @classmethod
    def of(cls, params: Params | None, joints) -> "Actuators":
        p = params if params is not None else Params()
        return cls(Actuator.of(p, j) for j in joints)

    def column(self, name: str) -> np.ndarray:
        """One parameter of every actuator, (joints,)."""
        return np.array([getattr(a, name) for a in self])

    def motor_torque(self, term: str, tau, theta_dot, theta_ddot) -> np.ndarray:
        """One term of the motor's torque balance (N m, motor side; samples x joints) along a motion followed exactly,
        theta_m = r theta (Tables A.1/A.2): ``load`` tau / r (the link-side load ``tau``, N m), ``coulomb``
        F_C sgn(theta_dot) (0 within :data:`TRACKING_REST_RAD_S`), ``viscous`` B r theta_dot, ``rotor`` J r theta_ddot
        (the rotor's inertia); ``theta_dot`` rad/s and ``theta_ddot`` rad/s^2 link side. No static friction above the
        Coulomb level, no backlash, no lag: the steady friction of a perfectly tracked command."""
        r = self.column("gear")
        if term == "load":
            return tau / r
        if term == "coulomb":
            return self.column("coulomb_friction") * np.sign(theta_dot) * (np.abs(theta_dot) > TRACKING_REST_RAD_S)
        if term == "viscous":
            return self.column("viscous_friction") * r * theta_dot
        if term == "rotor":
            return self.column("armature") * r * theta_ddot
        raise ValueError(f"unknown motor torque term {term!r}; known: {', '.join(TORQUE_TERMS)}")

    def current(self, motor_torque) -> np.ndarray:
        """The armature current magnitude (A) that makes ``motor_torque`` (N m, motor side): |tau_m| / k_phi."""
        return np.abs(motor_torque) / self.column("motor_constant")

    def link_friction_torque(self, link_velocity) -> np.ndarray:
        """The output bearings' friction at ``link_velocity`` (rad/s; ..., joints) as link-side torques (N m)."""
        return link_friction_torque(self.column("link_friction"), link_velocity)
