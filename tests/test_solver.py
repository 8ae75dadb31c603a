"""The trajectory solver (plir_twin.sim.solver): IK of the waypoints, B-spline, time scaling (Section 2.3.4)."""

import mujoco
import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.model.kinematics import Kinematics
from plir_twin.params import ACTUATORS, Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.dynamics import IDModel
from plir_twin.sim.solver import BINDING_BAND, scale_to_limits, solve, waypoint_angles
from plir_twin.trajectory.spline import fit, unscaled_waypoint_times

TRAJ1 = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]  # Section 4.1's trajectory 1
TRAJ2 = [(0, 0, 0.15), (0, 0.05, 0.25), (0, 0, 0.6)]  # trajectory 2
CLAMP = [(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)]  # Section 6.1


def _site_position(kin, theta):
    """End-effector centre straight from MuJoCo for a full theta (theta0..theta4), not through Kinematics."""
    m = kin.model
    d = mujoco.MjData(m)
    for name, value in zip(("line_rotation",) + kin.joints, theta):
        d.qpos[m.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(m, d)
    return d.site_xpos[m.site(kin.config.ee_site).id].copy()


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_waypoint_angles_reach_every_waypoint_within_the_ik_tolerance(gripper):
    """Section 5.1.2.1: DLS to 1 mm."""
    kin = Kinematics(gripper=gripper)
    q = waypoint_angles(kin, CLAMP)
    assert q.shape == (4, 4)
    for target, qi in zip(CLAMP, q):
        reached = _site_position(kin, kin.full(qi))
        assert np.linalg.norm(reached - target) < 1e-3
        assert np.all(qi >= kin.lower) and np.all(qi <= kin.upper)


def test_an_unreachable_waypoint_is_a_scenario_error_naming_it():
    """Two arms of 0.36 m and a 0.26 m core cannot reach 1.5 m along the line."""
    with pytest.raises(ScenarioError, match=r"waypoints\[1\] \(0\.0, 0\.0, 1\.5\)"):
        solve(from_waypoints([(0, 0, 0.15), (0, 0, 1.5)]))


@pytest.mark.parametrize(
    "waypoints, gripper, degree, method",
    [(TRAJ1, "front", 5, "interpolate"), (TRAJ2, "front", 3, "interpolate"), (CLAMP, "rear", 5, "interpolate"),
     (CLAMP, "front", 5, "approximate")],
)
def test_time_scaling_puts_the_binding_limit_in_its_band(waypoints, gripper, degree, method):
    """Section 2.3.4: scaled until every limit holds, the binding one within 2% of its limit."""
    r = solve(from_waypoints(waypoints, gripper=gripper, degree=degree, fit=method))
    lo, hi = 0.98, 1.0
    assert BINDING_BAND == (lo, hi)
    assert lo <= r.limit_ratio[r.binding_limit] <= hi
    assert r.binding_limit == max(r.limit_ratio, key=r.limit_ratio.get)
    assert all(v <= 1.0 for v in r.limit_ratio.values())
    assert r.time_scale > 1.0  # kappa = 100 ms exceeds a limit on the first pass (Section 2.3.4)


def test_equal_unscaled_intervals_eq_2_15_scaled_by_one_factor():
    """n = 3 intervals: t'_i = i/3 x 0.1 s, and every knot is scaled by the same 1/lambda (eq. 2.20)."""
    r = solve(from_waypoints(CLAMP))
    np.testing.assert_allclose(r.waypoint_times_s, np.array([0.0, 1 / 30, 2 / 30, 0.1]) * r.time_scale, rtol=1e-12)
    np.testing.assert_allclose(r.interval_times_s, r.interval_times_s[0], rtol=1e-12)
    assert r.duration_s == pytest.approx(0.1 * r.time_scale, rel=1e-12)


def test_the_trajectory_passes_its_waypoints_at_rest_at_both_ends():
    """Interpolating quintic with interval times on the 15 ms grid (0.6 s, 0.75 s): the joint angles at samples 0,
    40 and 90 are the IK solutions, the end effector is at the Cartesian waypoints (1 mm), and speed and
    acceleration are zero at both ends."""
    r = solve(from_waypoints(TRAJ1, interval_times=[0.6, 0.75]))
    assert r.time_scale == 1.0 and r.scaling_iterations == 1
    np.testing.assert_allclose(r.waypoint_times_s, [0.0, 0.6, 1.35], rtol=1e-12)
    np.testing.assert_allclose(np.diff(r.time_s), 0.015, rtol=1e-9)
    idx = [0, 40, 90]
    np.testing.assert_allclose(r.time_s[idx], [0.0, 0.6, 1.35], atol=1e-12)
    np.testing.assert_allclose(r.theta[idx], r.waypoint_theta[:, 1:], atol=1e-9)
    for k, target in zip(idx, TRAJ1):
        assert np.linalg.norm(r.ee_path[k] - target) < 1e-3
    for k in (0, -1):
        np.testing.assert_allclose(r.theta_dot[k], 0.0, atol=1e-9)
        np.testing.assert_allclose(r.theta_ddot[k], 0.0, atol=1e-7)


def test_given_interval_times_are_not_scaled_and_violations_are_penalised_eq_4_3():
    """0.3 s per interval is too fast for the speed limit: the record keeps 0.6 s and J^P = J + (1/lambda - 1) k."""
    r = solve(from_waypoints(TRAJ1, interval_times=[0.3, 0.3]))
    assert r.duration_s == pytest.approx(0.6)
    assert r.limit_ratio["speed"] > 1.0
    k = {"torque": 160.0, "speed": 160.0, "current": 10.0}  # Section 4.2.1
    for name, f in r.scaling_factors.items():
        assert r.penalties_C[name] == pytest.approx(max(f - 1.0, 0.0) * k[name], rel=1e-12)
    assert r.penalties_C["speed"] > 0
    assert r.charge_penalised_C == pytest.approx(r.charge_C + sum(r.penalties_C.values()), rel=1e-12)


def test_charge_is_the_trapezoid_rule_of_eq_2_33():
    r = solve(from_waypoints(TRAJ2, interval_times=[0.45, 0.9]))
    i, t = r.battery_current, r.time_s
    by_hand = sum((i[k] + i[k - 1]) / 2 * (t[k] - t[k - 1]) for k in range(1, len(t)))
    assert r.charge_C == pytest.approx(by_hand, rel=1e-12)
    np.testing.assert_allclose(r.battery_current, r.current.sum(axis=1) + 0.75, rtol=1e-12)  # I_C = 0.75 A


def test_unscaled_ratios_set_the_shape_of_the_time_scaling_tro():
    """Section 4.1: r'_0 = 0.065 s, r'_1 = 0.1 - 0.065 s (eq. 4.2): the scaled waypoint times keep that ratio."""
    r = solve(from_waypoints(TRAJ1), unscaled_intervals=[0.065, 0.035])
    t = r.waypoint_times_s
    assert t[1] / t[2] == pytest.approx(0.65, rel=1e-12)
    assert t[2] == pytest.approx(0.1 * r.time_scale, rel=1e-12)
    assert 0.98 <= r.limit_ratio[r.binding_limit] <= 1.0


def test_supply_voltage_sets_the_duration_when_the_speed_limit_binds():
    """Speed limit (V_max - I R)/(r k_phi) (eq. 2.21): half the voltage at least halves it where the speed binds, so a
    speed-bound manoeuvre takes about twice as long (up to the 2% band and the I R term)."""
    s = from_waypoints(TRAJ1)
    r12 = solve(s)
    r6 = solve(s, Params({f"{j}.supply_voltage": 6.0 for j in ACTUATORS}))
    assert r12.binding_limit == r6.binding_limit == "speed"
    assert 1.96 <= r6.duration_s / r12.duration_s <= 2.3
    assert r6.params_changed == {f"{j}.supply_voltage": 6.0 for j in ACTUATORS}


def test_limits_that_cannot_be_met_are_a_scenario_error():
    """A rear-arm torque limit of 0.5 N m is below the arm's static gravity torque: no duration meets it."""
    with pytest.raises(ScenarioError, match="cannot be met within 120 s"):
        solve(from_waypoints(TRAJ1), Params({"rear_arm.torque_limit": 0.5}))


def test_the_record_holds_the_time_scaled_spline_itself_and_the_id_evaluator_reproduces_it_exactly():
    """The command is the B-spline the time scaling checked (never rebuilt from the record): evaluating it
    again on the ID model gives the same record, bit for bit, and its knots span the trajectory."""
    from plir_twin.sim.evaluator import IDModelEvaluator

    rec = solve(from_waypoints(TRAJ1))
    c = rec.command
    assert c.trajectory.t[0] == 0.0 and c.trajectory.t[-1] == pytest.approx(rec.duration_s, abs=1e-12)
    again = IDModelEvaluator().evaluate(c)
    for name in ("time_s", "theta", "tau_static", "tau_dynamic", "battery_current"):
        np.testing.assert_array_equal(getattr(again, name), getattr(rec, name))
    assert again.charge_C == rec.charge_C and again.limit_ratio == rec.limit_ratio
    # equal unscaled intervals (kappa / 2 each) times the one scaling factor
    np.testing.assert_allclose(c.waypoint_times_s, [0.0, 0.05 * c.time_scale, 0.1 * c.time_scale], rtol=1e-12)


def test_scale_to_limits_divides_the_knots_and_keeps_the_path():
    idm = IDModel()
    q = waypoint_angles(idm.kin, TRAJ1)
    base = fit(unscaled_waypoint_times(2), q, 5)
    spline, ev, s, iterations = scale_to_limits(idm, base)
    assert 1 <= iterations <= 40
    np.testing.assert_allclose(spline.t, base.t * s, rtol=1e-12)
    u = np.linspace(0.0, 0.1, 23)
    np.testing.assert_allclose(spline(u * s), base(u), atol=1e-12)  # same angles at scaled times
    np.testing.assert_allclose(spline(u * s, 1), base(u, 1) / s, atol=1e-9)  # velocities x lambda
    assert 0.98 <= max(ev["ratio"].values()) <= 1.0


def test_given_waypoint_solutions_are_used_as_they_are():
    kin = Kinematics()
    q = waypoint_angles(kin, TRAJ1)
    a = solve(from_waypoints(TRAJ1, interval_times=[0.75, 0.75]))
    b = solve(from_waypoints(TRAJ1, interval_times=[0.75, 0.75]), waypoint_q=q)
    np.testing.assert_array_equal(a.theta, b.theta)
    q2 = q.copy()
    q2[1, 2] += 0.05
    c = solve(from_waypoints(TRAJ1, interval_times=[0.75, 0.75]), waypoint_q=q2)
    assert c.theta[np.argmin(np.abs(c.time_s - 0.75)), 2] == pytest.approx(q2[1, 2], abs=1e-9)
