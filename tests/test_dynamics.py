import math

import mujoco
import numpy as np
import pytest

from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.dynamics import IDModel, Limits, analyse_limits, charge, penalised_charge, sample_times, tracking_currents
from plir_twin.sim.solver import solve, waypoint_angles
from plir_twin.trajectory.spline import interpolate, waypoint_times

TRAJ1 = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]


@pytest.fixture(scope="module")
def idm():
    return IDModel()


def test_sample_grid():
    t = sample_times(0.1)
    np.testing.assert_allclose(t, [0, 0.015, 0.03, 0.045, 0.06, 0.075, 0.09, 0.1])
    assert len(sample_times(0.03)) == 3


def test_charge_of_constant_current_is_current_times_duration():
    t = sample_times(1.93)
    assert charge(t, np.full_like(t, 2.5), 0.75) == pytest.approx(2.5 * 1.93, rel=1e-12)
    assert charge(t, np.full_like(t, 0.75), 0.75) == pytest.approx(0.75 * 1.93, rel=1e-12)


def test_penalised_charge_equals_charge_without_violation():
    J = 3.21
    JP, pen = penalised_charge(J, {"torque": 0.7, "speed": 1.0, "current": 0.2})
    assert JP == J and pen == {"torque": 0.0, "speed": 0.0, "current": 0.0}
    JP2, pen2 = penalised_charge(J, {"torque": 1.1, "speed": 1.05, "current": 1.5})
    assert pen2["torque"] == pytest.approx(0.1 * 160) and pen2["speed"] == pytest.approx(0.05 * 160)
    assert pen2["current"] == pytest.approx(0.5 * 10) and JP2 == pytest.approx(J + 16 + 8 + 5)


def test_static_torque_is_independent_statics(idm):
    """tau_static from the ID model equals sum m g x lever over the outboard bodies (independent computation)."""
    kin = idm.kin
    m = kin.model
    rng = np.random.default_rng(11)
    q = rng.uniform(kin.lower * 0.5, kin.upper * 0.5, size=(15, 4))
    out = idm.inverse(q, np.zeros_like(q), np.zeros_like(q))
    g = np.array([-9.81, 0.0, 0.0])
    for i in range(len(q)):
        d = mujoco.MjData(m)
        d.qpos[:] = np.concatenate(([out["theta0"][i]], q[i]))
        mujoco.mj_kinematics(m, d)
        for k, name in enumerate(kin.joints):
            j = m.joint(name)
            child = m.jnt_bodyid[j.id]
            moment = np.zeros(3)
            for b in range(child, m.nbody):
                a = b
                while a > child:
                    a = m.body_parentid[a]
                if a == child:
                    moment += np.cross(d.xipos[b] - d.xanchor[j.id], m.body_mass[b] * g)
            assert out["tau_static"][i, k] == pytest.approx(-d.xaxis[j.id] @ moment, abs=1e-9)
    np.testing.assert_allclose(out["tau_dynamic"], 0.0, atol=1e-9)


def test_id_torques_reproduce_accelerations_in_forward_dynamics(idm):
    kin = idm.kin
    q_wp = waypoint_angles(kin, TRAJ1)
    s = interpolate(waypoint_times([0.9, 0.7]), q_wp, 5)
    t = sample_times(1.6)
    q, qd, qdd = s(t), s(t, 1), s(t, 2)
    out = idm.inverse(q, qd, qdd)
    m = kin.model  # rigid model without gravity compensation: apply static + dynamic torque
    d = mujoco.MjData(m)
    for i in range(0, len(t), 7):
        d.qpos[:] = np.concatenate(([out["theta0"][i]], q[i]))
        d.qvel[:] = np.concatenate(([0.0], qd[i]))
        # theta0 is passive and quasi-static in the ID model: apply whatever holds it still
        tau = out["tau_static"][i] + out["tau_dynamic"][i]
        d.qacc[:] = np.concatenate(([0.0], qdd[i]))
        mujoco.mj_inverse(m, d)
        held = d.qfrc_inverse[0]
        d.qfrc_applied[:] = np.concatenate(([held], tau))
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qacc[1:], qdd[i], atol=1e-8, rtol=1e-8)
        assert abs(d.qacc[0]) < 1e-8


def test_time_scaling_meets_every_limit_with_the_binding_one_at_it():
    for wps in (TRAJ1, [(0, 0, 0.15), (0, 0.05, 0.25), (0, 0, 0.6)], [(0, 0, 0.2), (0, 0.1, 0.4), (0, 0.1, 0.6), (0, 0, 0.8)]):
        r = solve(from_waypoints(wps))
        ratios = r.limit_ratio
        assert max(ratios.values()) <= 1.0
        assert ratios[r.binding_limit] >= 0.98
        # the record is self-consistent
        assert r.duration_s == pytest.approx(r.waypoint_times_s[-1])
        np.testing.assert_allclose(r.current, np.abs(r.tau) / (0.019 * 488) * np.array([1, 1, 0.019 * 488 / (0.007 * 516), 1]), rtol=1e-12)
        np.testing.assert_allclose(r.battery_current, r.current.sum(1) + 0.75, rtol=1e-12)


def test_torque_limit_binds_when_it_is_the_weakest():
    """With a high supply voltage (speed limit far away) the torque limit binds, and the scaling is exact
    (dynamic torque scales with 1/lambda^2) so it takes few passes."""
    joints = ("gripper", "rear_arm", "core", "front_arm")
    p = Params({f"{j}.supply_voltage": 60.0 for j in joints} | {"battery.peak_current": 100.0})
    r = solve(from_waypoints(TRAJ1), p)
    assert r.binding_limit == "torque"
    assert 0.98 <= r.limit_ratio["torque"] <= 1.0
    assert r.scaling_iterations <= 4


def test_speed_limit_formula_eq_2_21():
    lim = Limits.from_params(Params(), ("gripper", "rear_arm", "core", "front_arm"))
    current = np.array([[0.0, 1.0, 0.0, 5.0]])
    np.testing.assert_allclose(lim.speed_limit(current), [[12 / 9.272, 11 / 9.272, 12 / 3.612, 7 / 9.272]], rtol=1e-12)


def test_speed_factor_meets_the_limit_after_scaling():
    """Eq. 2.29's c: scaling by a/c brings speed and limit to the same value when the torque is static."""
    lim = Limits.from_params(Params(), ("gripper", "rear_arm", "core", "front_arm"))
    static = np.array([[10.0, 5.0, 0.0, 2.0]])
    out = analyse_limits(static, np.zeros((1, 4)), np.array([[2.0, 0.1, 0.1, 0.1]]), lim)
    f = out["factor"]["speed"]
    b = lim.speed_limit(lim.currents(static))[0, 0]
    a = 2.0
    assert out["ratio"]["speed"] == pytest.approx(a / b)
    # eq. 2.25 holds at c = a / f: a/c = sqrt(I_b / I_c)
    c = a / f
    I_b = (12 - b * 9.272) / 1.0
    I_c = (12 - c * 9.272) / 1.0
    assert a / c == pytest.approx(np.sqrt(I_b / I_c), rel=1e-9)


def test_interval_times_are_used_as_given_and_penalised():
    r = solve(from_waypoints(TRAJ1, interval_times=[0.3, 0.3]))
    np.testing.assert_allclose(r.interval_times_s, [0.3, 0.3])
    assert max(r.limit_ratio.values()) > 1.0
    assert r.charge_penalised_C > r.charge_C
    r2 = solve(from_waypoints(TRAJ1, interval_times=[2.0, 2.0]))
    assert max(r2.limit_ratio.values()) < 1.0 and r2.charge_penalised_C == r2.charge_C


def test_speed_check_with_a_braking_current_raises_the_limit_instead_of_lowering_it():
    """Eq. 2.21 with the current signed along the motion: a motor that brakes (I against omega) needs less than the
    supply voltage, V = r k_phi omega + I R, so its limit is above the no-load speed; |I| would put it below."""
    lim = Limits.from_params(Params(), ("gripper", "rear_arm", "core", "front_arm"))
    no_load = lim.supply_voltage / (lim.gear * lim.motor_constant)
    speed = np.array([[0.0, 1.2, 0.0, 0.0]])  # rear arm at 93% of its no-load speed (1.294 rad/s)
    zeros = np.zeros((1, 4))
    cur = np.array([[0.0, 3.0, 0.0, 0.0]])
    drive = analyse_limits(zeros, zeros, speed, lim, current=cur, current_along=cur)
    brake = analyse_limits(zeros, zeros, speed, lim, current=cur, current_along=-cur)
    legacy = analyse_limits(zeros, zeros, speed, lim, current=cur)
    assert drive["ratio"]["speed"] == pytest.approx(1.2 / ((12.0 - 3.0) / 9.272), rel=1e-9)  # 1.236: violated
    assert legacy["ratio"]["speed"] == drive["ratio"]["speed"]
    assert brake["ratio"]["speed"] == pytest.approx(1.2 / ((12.0 + 3.0) / 9.272), rel=1e-9)  # 0.742
    assert brake["speed_limit"][0, 1] > no_load[1]
    assert brake["factor"]["speed"] <= 1.0 < drive["factor"]["speed"]


def _inverse_one_at_a_time(idm, q, qd, qdd):
    """The ID model's torques the straightforward way: each sample on its own, eq. 2.1's theta0 from the centre of
    mass at theta0 = 0, then ``mj_inverse`` at it."""
    m = idm.model
    d = mujoco.MjData(m)
    mass = m.body_mass
    out = {k: [] for k in ("theta0", "tau_static", "tau_dynamic", "parts")}
    for i in range(len(q)):
        d.qpos[:] = np.concatenate(([0.0], q[i]))
        mujoco.mj_kinematics(m, d)
        com = (mass @ d.xipos) / mass.sum()
        th0 = math.atan2(com[1], -com[0])
        d.qpos[0] = th0
        d.qvel[:] = np.concatenate(([0.0], qd[i]))
        d.qacc[:] = np.concatenate(([0.0], qdd[i]))
        mujoco.mj_inverse(m, d)
        out["theta0"].append(th0)
        out["tau_static"].append(d.qfrc_gravcomp[1:].copy())
        out["tau_dynamic"].append(d.qfrc_inverse[1:].copy())
        out["parts"].append(np.vstack([np.zeros(3), d.xanchor[1:5], d.site_xpos[m.site(idm.config.ee_site).id]]))
    return {k: np.array(v) for k, v in out.items()}


def test_inverse_is_the_one_sample_at_a_time_computation_to_the_last_bit(idm):
    """The batched loops of IDModel.inverse (theta0 of every sample at once) give exactly the numbers of the
    straightforward per-sample computation, on random configurations and on a solved trajectory."""
    kin = idm.kin
    rng = np.random.default_rng(5)
    q = rng.uniform(kin.lower * 0.8, kin.upper * 0.8, size=(200, 4))
    qd, qdd = rng.normal(0.0, 1.0, size=(200, 4)), rng.normal(0.0, 5.0, size=(200, 4))
    r = solve(from_waypoints(TRAJ1))
    for args in ((q, qd, qdd), (r.theta, r.theta_dot, r.theta_ddot)):
        got, want = idm.inverse(*args), _inverse_one_at_a_time(idm, *args)
        for k in want:
            assert np.array_equal(got[k], want[k]), k


JOINTS = ("gripper", "rear_arm", "core", "front_arm")


def test_tracking_currents_are_appendix_a_torque_balance_by_hand():
    """k_phi I = tau / r + tau_C sgn(omega) + B r omega + J_m r alpha with Table A.1 (arms) and A.2 (core), worked by hand:
    rear arm at 0.5 rad/s, 2 rad/s^2 under 10 N m: (10/488 + 0.0171 + 5.71e-5 * 488 * 0.5 + 2e-5 * 488 * 2) / 0.019;
    core at -0.3 rad/s under -2 N m: |-2/516 - 0.002 - 2.2e-6 * 516 * 0.3| / 0.007."""
    p = Params()
    tau = np.array([[0.0, 10.0, -2.0, 0.0]])
    w = np.array([[0.0, 0.5, -0.3, 0.0]])
    a = np.array([[0.0, 2.0, 0.0, 0.0]])
    i = tracking_currents(tau, w, a, p, JOINTS)
    assert i[0, 1] == pytest.approx(3.7391686, rel=1e-7)
    assert i[0, 2] == pytest.approx(0.8880756, rel=1e-7)
    assert i[0, 0] == 0.0 and i[0, 3] == 0.0  # at rest and unloaded: no Coulomb term, no current
    # Coulomb friction alone while every joint turns: 3 x 0.0171 / 0.019 + 0.002 / 0.007 = 2.986 A
    assert tracking_currents(np.zeros((1, 4)), np.full((1, 4), 0.2), np.zeros((1, 4)), p, JOINTS, ("coulomb",)).sum() == pytest.approx(2.9857143, rel=1e-7)
    with pytest.raises(ValueError, match="unknown terms"):
        tracking_currents(tau, w, a, p, JOINTS, ("load", "stiction"))


def test_tracking_currents_with_the_load_only_are_the_id_models(idm):
    """With the load term alone the perfectly tracked current is the ID model's |tau| / (k_phi r) (eq. 2.22), and every
    friction term added to it raises trajectory 1's charge (measured: 5.65 -> 8.21 -> 10.93 C at [1.2, 0.7] s)."""
    p = Params()
    rec = solve(from_waypoints(TRAJ1, gripper="front"), p)
    tau = rec.tau_static + rec.tau_dynamic
    np.testing.assert_allclose(tracking_currents(tau, rec.theta_dot, rec.theta_ddot, p, rec.joints, ("load",)), np.abs(rec.current), rtol=1e-12, atol=1e-12)
    ic = p["battery.component_current"]
    js = [charge(rec.time_s, tracking_currents(tau, rec.theta_dot, rec.theta_ddot, p, rec.joints, terms).sum(axis=1) + ic, ic)
          for terms in (("load",), ("load", "coulomb"), ("load", "coulomb", "viscous"))]
    assert js[0] == pytest.approx(rec.charge_C, rel=1e-9)
    assert js[0] < js[1] < js[2]
