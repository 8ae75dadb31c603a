"""The trajectory solver: scenario -> IK -> B-spline -> ID model -> time scaling -> command and record.

Section 2.3.4 and Figure 2.11: with no interval times given, the waypoints get equal
unscaled intervals summing to kappa = 0.1 s (eq. 2.15), which violates a limit; the common
knot vector is then scaled (eq. 2.20) by the largest factor 1/lambda of the torque, speed
and current limits (eqs. 2.19, 2.30, 2.31) and the check repeated until every limit holds
with the binding one within 2% of its limit. With interval times given (ITO, Section 4.2)
the trajectory is evaluated as it is and violations are reported and penalised (eq. 4.3).
"""

from __future__ import annotations

import math
import time

import numpy as np

from plir_twin import budget
from plir_twin.exceptions import ReachabilityError, ScenarioError
from plir_twin.model.twin import Twin, Twins, as_twin, params_of
from plir_twin.params import Params
from plir_twin.scenario import Scenario
from plir_twin.sim.dynamics import LIMITS, MAX_CHARGE_C, IDModel
from plir_twin.sim.dynamics import id_model as _id_model
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.trajectory.command import Command, from_waypoints
from plir_twin.trajectory.spline import KAPPA_S, fit, scale_time, unscaled_waypoint_times, waypoint_times

BINDING_BAND = (0.98, 1.0)  # the binding limit's ratio after scaling
MAX_SCALING_ITERATIONS = 40
MAX_DURATION_S = budget.DEFAULT.trajectory_s  # the default limit; the scaling loop uses plir_twin.budget's current one


def waypoint_angles(kin, waypoints, source: str = "") -> np.ndarray:
    """IK of every waypoint, each started from the previous solution (first from home): (n + 1, 4).
    ``source``: the scenario file, named in the error when a waypoint is out of reach."""
    out, q = [], None
    where = f"{source}: " if source else ""
    for i, w in enumerate(np.asarray(waypoints, float)):
        try:
            r = kin.ik(w, start=q)
        except ReachabilityError as exc:
            raise ScenarioError(f"{where}waypoints[{i}] {tuple(float(v) for v in w)}: {exc}") from None
        q = r.q
        out.append(q)
    return np.array(out)


def _max_ratio(ev) -> float:
    return max(ev["ratio"].values())


def scale_to_limits(model: IDModel, base_spline):
    """Scale ``base_spline``'s knots until every limit holds and the binding one is within 2% of it.

    Returns (spline, evaluation, total factor 1/lambda applied, iterations). Uses the
    dissertation's factors first (a torque-bound trajectory converges in one or two passes,
    as Section 2.3.4 reports), then bisection on the factor if a pass overshoots.
    """
    lo, hi = BINDING_BAND
    s = 1.0  # total 1/lambda: duration = s * kappa
    feasible, infeasible = None, None  # bracketing factors
    ev = model.evaluate(base_spline)
    for it in range(1, MAX_SCALING_ITERATIONS + 1):
        r = _max_ratio(ev)
        if r > hi:
            infeasible = s if infeasible is None else max(infeasible, s)
        elif r < lo:
            feasible = s if feasible is None else min(feasible, s)
        else:
            return scale_time(base_spline, 1.0 / s), ev, s, it
        f = max(ev["factor"].values())
        proposal = s * min(max(f, 0.1), 10.0) * (1.0005 if r > hi else 0.9995)
        if feasible is not None and infeasible is not None and not (infeasible < proposal < feasible):
            proposal = 0.5 * (feasible + infeasible)  # bisection once bracketed
        limit = budget.current().trajectory_s
        if proposal * KAPPA_S > limit:
            raise ScenarioError(f"the limits cannot be met within {limit:g} s (the next time scaling factor, {proposal:.3g}, would make "
                                f"the trajectory {proposal * KAPPA_S:.4g} s; raise the limit with {budget.OPTION['trajectory_s']} S)")
        s = proposal
        ev = model.evaluate(scale_time(base_spline, 1.0 / s))
    raise ScenarioError(f"time scaling did not converge in {MAX_SCALING_ITERATIONS} iterations (last ratio {_max_ratio(ev):.4f})")


def id_model(twin: Twin | Params | None, gripper: str | None = None) -> IDModel:
    """The ID model of a Twin (kept by the Twin, one per thread); Params and ``gripper``: a new Twin's."""
    return _id_model(twin, gripper)


def _command(scenario: Scenario, idm: IDModel, q_wp, t_wp, spline, factor: float = 1.0, iterations: int = 0) -> Command:
    return from_waypoints(
        scenario.gripper, idm.joints, scenario.waypoints, q_wp, [idm.kin.line_rotation(q) for q in q_wp], t_wp,
        scenario.degree, scenario.fit, scenario.name, spline=spline, time_scale=float(factor), scaling_iterations=iterations,
    )


def _waypoint_q(scenario: Scenario, idm: IDModel, waypoint_q) -> np.ndarray:
    if len(scenario.waypoints) < 2:
        raise ScenarioError(f"{scenario.source}: waypoints: need at least two waypoints")
    return waypoint_angles(idm.kin, scenario.waypoints, scenario.source) if waypoint_q is None else np.asarray(waypoint_q, float)


def command_at(scenario: Scenario, interval_times, params: Twin | Params | None = None, waypoint_q=None) -> Command:
    """The command through the scenario's waypoints at the given interval times r (ITO, Section 4.2): no scaling.
    ``params``: the scenario's gripper's Twin (or a parameter set, for which a Twin is built)."""
    t_wp = waypoint_times(interval_times)
    budget.check_trajectory(float(t_wp[-1]), f"{scenario.source}: the trajectory at interval times {_seconds(interval_times)}")
    idm = id_model(as_twin(params, scenario.gripper))
    q_wp = _waypoint_q(scenario, idm, waypoint_q)
    return _command(scenario, idm, q_wp, t_wp, fit(t_wp, q_wp, scenario.degree, scenario.fit), iterations=1)


def _seconds(values) -> str:
    return "[" + ", ".join(f"{float(v):.4g}" for v in values) + "] s"


def _check_charge(scenario: Scenario, ev: dict, command: Command) -> None:
    """Refuse an ID-model result whose charge is not finite or not physical (the interval times ask the impossible)."""
    J = ev["charge_C"]
    if math.isfinite(J) and abs(J) <= MAX_CHARGE_C:
        return
    r = ev["ratio"]
    worst = max(r, key=r.get)
    raise ScenarioError(
        f"{scenario.source}: the ID model's charge J = {J:.3g} C over the {command.duration_s:.4g} s trajectory is not physical "
        f"(more than {MAX_CHARGE_C:.0e} C, or not finite; peak {worst} {r[worst]:.3g} x its limit): the interval times "
        f"{_seconds(command.interval_times_s)} are too short for the robot"
    )


def id_record(command: Command, ev: dict, params: Twin | Params, wall_s: float = 0.0) -> TrajectoryRecord:
    """The record of the ID model's evaluation ``ev`` (:meth:`IDModel.evaluate`) of ``command``."""
    ratios = ev["ratio"]
    arrays = ("time_s", "theta", "theta_dot", "theta_ddot", "theta_dddot", "theta0", "tau_static", "tau_dynamic",
              "current", "battery_current", "speed_limit", "parts")
    return TrajectoryRecord(
        command=command, model="id", **{k: ev[k] for k in arrays},
        charge_C=ev["charge_C"], charge_penalised_C=ev["charge_penalised_C"], penalties_C=ev["penalties_C"],
        limit_ratio=dict(ratios), scaling_factors=dict(ev["factor"]), binding_limit=max(LIMITS, key=lambda k: ratios[k]),
        params_changed=params_of(params).changed(), wall_s=wall_s,
    )


def _solve_arguments(scenario, params) -> tuple[Scenario, Params]:
    """:func:`solve`'s scenario (a path to a scenario file is loaded) and parameters, else a PlirError naming the argument."""
    from pathlib import Path

    from plir_twin.exceptions import ParameterError

    if isinstance(scenario, (str, Path)):
        from plir_twin.scenario import load

        scenario = load(scenario)
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"solve: scenario must be a Scenario or the path of a scenario file, got {type(scenario).__name__}")
    if params is not None and not isinstance(params, (Params, Twin, Twins)):
        raise ParameterError(f"solve: params must be a Twin, a Params or None, got {type(params).__name__}")
    return scenario, params if params is not None else Params()


def solve(
    scenario: Scenario,
    params: Twin | Params | None = None,
    unscaled_intervals=None,
    waypoint_q: np.ndarray | None = None,
) -> TrajectoryRecord:
    """Solve a scenario on the ID model: its command and the ID model's record of it.

    With the scenario's ``interval_times`` the trajectory is evaluated as it is; otherwise it is
    time-scaled to the limits (Section 2.3.4) from equal unscaled intervals, or from
    ``unscaled_intervals`` (TRO, Section 4.1: the unscaled ratios r', summing to kappa). The
    record's command carries the time-scaled spline itself. ``waypoint_q``: the waypoints' IK
    solutions (n + 1, 4) when the caller already has them (the optimiser reuses them).
    """
    t_start = time.perf_counter()
    scenario, _ = _solve_arguments(scenario, params)
    twin = as_twin(params, scenario.gripper)
    p = twin.params
    idm = id_model(twin)
    q_wp = _waypoint_q(scenario, idm, waypoint_q)
    n = len(q_wp) - 1
    if unscaled_intervals is None and scenario.interval_times is not None:
        command = command_at(scenario, scenario.interval_times, twin, q_wp)
        ev = idm.evaluate(command.trajectory)
        _check_charge(scenario, ev, command)
    else:
        t_unscaled = waypoint_times(unscaled_intervals) if unscaled_intervals is not None else unscaled_waypoint_times(n, KAPPA_S)
        base = fit(t_unscaled, q_wp, scenario.degree, scenario.fit)
        spline, ev, factor, iterations = scale_to_limits(idm, base)
        command = _command(scenario, idm, q_wp, t_unscaled * factor, spline, factor, iterations)
    return id_record(command, ev, p, wall_s=time.perf_counter() - t_start)
