"""J_LB: a lower bound on the charge of a rest-to-rest manoeuvre, below every command any optimiser can reach (issue 28).

From rest at joint angles ``q_start`` to rest at ``q_end`` (the scenario's first and last waypoints), any path and
times that keep eq. 2.21's speed limit cost at least (C)

    J_LB = min over T >= T_min of  I_C T + max(0, E_lift + sum_j F_C r |dq| + sum_j B r^2 dq^2 / T) / V_max

with ``model="tracking"`` (perfect tracking, :func:`plir_twin.sim.dynamics.tracking_currents`: Appendix A's Coulomb
and viscous friction and rotor inertia on the ID model's load) or, without the friction terms, ``model="id"`` (the ID
model's load only, eq. 2.22). T_min = max_j |dq_j| / omega_max_j, omega_max = V_max / (r k_phi) the no-load speed
(Section 4.1.3); E_lift = PE(q_end) - PE(q_start) (J), the gravity work over the net lift; |dq| each joint's least
travel. Why it is a bound: |omega| <= omega_max gives |I| >= I omega / omega_max, so the charge is at least the
electrical energy over V_max, and from rest to rest the inertial terms do no net work. The terms dropped (I^2 R,
static friction, the bearing's friction, backlash, lag), the proof and why the planner's path is not used:
docs/optimisation.md#targets-restated-optimiseboundpy-optimisereferencepy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from plir_twin.exceptions import ScenarioError
from plir_twin.model.actuator import Actuators
from plir_twin.model.twin import Twin, as_twin
from plir_twin.sim.dynamics import id_model
from plir_twin.sim.solver import waypoint_angles

MODELS = ("tracking", "id")


@dataclass(frozen=True)
class ChargeBound:
    """J_LB and its terms (C), the time it is taken at (s) and what it is computed from; per-joint tuples in
    ``joints`` order."""

    model: str  # "tracking" (perfect tracking, Appendix A's friction) or "id" (the ID model's load only)
    charge_C: float  # J_LB
    duration_s: float  # the T that minimises the bound (>= min_duration_s)
    min_duration_s: float  # T_min: the slowest joint's |dq| at its no-load speed
    component_C: float  # I_C T
    coulomb_C: float  # E_coulomb / V_max
    viscous_C: float  # E_viscous(T) / V_max
    load_C: float  # E_lift / V_max (negative where the end lies lower)
    lift_J: float  # E_lift = PE(q_end) - PE(q_start)
    supply_voltage_V: float
    joints: tuple[str, ...]
    travel_rad: tuple[float, ...]  # |q_end - q_start| per joint
    no_load_speed_rad_s: tuple[float, ...]  # V_max / (r k_phi) per joint

    def as_dict(self) -> dict:
        return asdict(self)


def potential_energy_J(twin, q) -> float:
    """The robot's gravitational potential energy (J, relative to the line's axis) at joint angles ``q`` (4,), with the
    line rotation theta0 at its static equilibrium (eq. 2.1, as the ID model takes it): -sum_i m_i g . x_i."""
    idm = id_model(twin)
    q = np.asarray(q, float).reshape(1, -1)
    theta0 = float(idm.inverse(q, np.zeros_like(q), np.zeros_like(q))["theta0"][0])
    m = idm.model
    d = mujoco.MjData(m)
    d.qpos[:] = np.concatenate(([theta0], q[0]))
    mujoco.mj_kinematics(m, d)
    return float(-(m.body_mass @ (d.xipos @ m.opt.gravity)))


def _best_duration(t_min: float, ic: float, e0: float, c: float, v: float) -> float:
    """The T >= t_min minimising I_C T + max(0, (e0 + c / T) / V) (convex in T)."""
    if c <= 0.0:
        return t_min
    t = np.sqrt(c / (v * ic)) if ic > 0.0 else np.inf  # the stationary point of I_C T + c / (V T)
    if e0 < 0.0:
        t = min(t, c / -e0)  # beyond c / -e0 the actuator term is 0 and only I_C T grows
    return float(max(t_min, t))


def lower_bound(twin, q_start, q_end, model: str = "tracking") -> ChargeBound:
    """J_LB (module docstring) of a rest-to-rest manoeuvre from joint angles ``q_start`` to ``q_end`` (4,, rad, the
    twin's joint order) on ``twin`` (a Twin, or Params for the front gripper); ``model`` one of :data:`MODELS`."""
    if model not in MODELS:
        raise ScenarioError(f"bound model must be one of {', '.join(MODELS)}, got {model!r}")
    tw = twin if isinstance(twin, Twin) else as_twin(twin, "front")
    acts = Actuators.of(tw.params, tw.joints)
    v_all = acts.column("supply_voltage")
    if np.ptp(v_all) > 0.0:
        raise ScenarioError(f"the charge bound sums the joints' work at one supply voltage; the joints' differ: {v_all.tolist()}")
    v = float(v_all[0])
    r, k = acts.column("gear"), acts.column("motor_constant")
    dq = np.abs(np.asarray(q_end, float) - np.asarray(q_start, float))
    w_max = v / (r * k)
    t_min = float(np.max(dq / w_max))
    ic = float(tw.params["battery.component_current"])
    lift = potential_energy_J(tw, q_end) - potential_energy_J(tw, q_start)
    e_coul = float(np.sum(acts.column("coulomb_friction") * r * dq)) if model == "tracking" else 0.0
    c_visc = float(np.sum(acts.column("viscous_friction") * r**2 * dq**2)) if model == "tracking" else 0.0
    t = _best_duration(t_min, ic, lift + e_coul, c_visc, v)
    e_visc = c_visc / t if t > 0.0 else 0.0
    actuators_C = max(0.0, (lift + e_coul + e_visc) / v)
    return ChargeBound(model=model, charge_C=ic * t + actuators_C, duration_s=t, min_duration_s=t_min, component_C=ic * t,
                       coulomb_C=e_coul / v, viscous_C=e_visc / v, load_C=lift / v, lift_J=lift, supply_voltage_V=v,
                       joints=tuple(tw.joints), travel_rad=tuple(dq.tolist()), no_load_speed_rad_s=tuple(w_max.tolist()))


def scenario_bound(scenario, twin=None, model: str = "tracking") -> ChargeBound:
    """:func:`lower_bound` between the scenario's first and last waypoints (IK as the solver does it:
    :func:`plir_twin.sim.solver.waypoint_angles`) on ``twin`` (default: a Twin of the defaults and the scenario's gripper)."""
    tw = as_twin(twin, scenario.gripper)
    q = waypoint_angles(tw.kinematics, scenario.waypoints, str(getattr(scenario, "source", "") or ""))
    return lower_bound(tw, q[0], q[-1], model)
