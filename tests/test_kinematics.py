import mujoco
import numpy as np
import pytest

from plir_twin.exceptions import ReachabilityError
from plir_twin.model.kinematics import DISSERTATION_WAYPOINTS, Kinematics
from plir_twin.model.mjcf import build_model, configuration
from plir_twin.params import Params


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def _twin_end_effector(theta, gripper="front"):
    """End effector through the full twin model (motor hinges = theta, backlash centred): an independent FK path."""
    cfg = configuration(gripper)
    m = build_model(gripper=gripper)
    d = mujoco.MjData(m)
    d.qpos[m.joint("line_rotation").qposadr[0]] = theta[0]
    for name, q in zip(cfg.joints, theta[1:]):
        d.qpos[m.joint(f"{name}_motor").qposadr[0]] = q
    mujoco.mj_kinematics(m, d)
    return d.site(cfg.ee_site).xpos.copy()


def _admissible_targets(kin, n, seed=0):
    """Targets spread over the reachable admissible workspace: FK of random configurations whose end
    effector lies in the planning box (Section 2.4) on the admissible side (y >= 0, Figure 3.9) with the
    core below the line."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(kin.lower, kin.upper)
        try:
            f = kin.forward(kin.full(q))
        except ReachabilityError:
            continue
        s = f["detached_gripper"]
        if not (-0.35 <= s[0] <= 0.05 and 0.0 <= s[1] <= 0.4 and 0.05 <= s[2] <= 0.9):
            continue
        if not all(f[k][0] < -0.05 for k in ("theta2", "theta3", "theta4")):
            continue
        out.append(s)
    return np.array(out)


def test_ik_fk_round_trip_over_the_workspace(kin):
    targets = _admissible_targets(kin, 500)
    # spread: the sample covers the box, not one corner
    assert np.ptp(targets[:, 0]) > 0.3 and np.ptp(targets[:, 1]) > 0.3 and np.ptp(targets[:, 2]) > 0.6
    for t in targets:
        r = kin.ik(t)
        assert r.residual_m <= 1e-3
        assert np.linalg.norm(_twin_end_effector(r.theta) - t) <= 1e-3
        assert kin.lower[0] <= r.q[0] <= kin.upper[0]


@pytest.mark.parametrize("target", DISSERTATION_WAYPOINTS)
@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_every_dissertation_waypoint_is_reachable_below_the_line(target, gripper):
    k = Kinematics(gripper=gripper)
    r = k.ik(target)
    assert r.residual_m <= 1e-3
    assert np.linalg.norm(_twin_end_effector(r.theta, gripper) - np.array(target)) <= 1e-3
    f = k.forward(r.theta)
    assert all(f[name][0] < 0 for name in ("theta2", "theta3", "theta4"))  # core and arm joints below the line


def test_line_rotation_is_the_torque_balance(kin):
    """theta0 zeroes the gravity torque about the line, with the centre of mass (from body masses) under it."""
    rng = np.random.default_rng(3)
    m = kin.model
    for _ in range(50):
        q = rng.uniform(kin.lower * 0.6, kin.upper * 0.6)
        theta = kin.full(q)
        assert abs(kin.line_torque(theta)) < 1e-9
        d = mujoco.MjData(m)
        d.qpos[:] = theta  # rigid model: qpos is theta
        mujoco.mj_kinematics(m, d)
        com = (m.body_mass[:, None] * d.xipos).sum(0) / m.body_mass.sum()
        assert abs(com[1]) < 1e-9 and com[0] < 0
        # stable: a small extra rotation produces a restoring torque
        assert kin.line_torque(theta + np.array([1e-3, 0, 0, 0, 0])) > 0


def test_sideways_reach_rotates_the_robot_about_the_line(kin):
    r = kin.ik((0.0, 0.1, 0.4))
    assert r.theta[0] > 0.02  # the detached gripper out at +y swings the robot about the line
    assert kin.ik((0.0, 0.0, 0.6)).theta[0] == pytest.approx(0.0, abs=1e-12)


def test_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(kin.lower * 0.5, kin.upper * 0.5)
        _, J = kin.jacobian(q)
        h = 1e-6
        Jn = np.column_stack([(kin.end_effector(q + h * e) - kin.end_effector(q - h * e)) / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(J, Jn, atol=1e-7)


@pytest.mark.parametrize("target", [(0.0, 0.0, 1.2), (0.8, 0.0, 0.2), (-1.1, 0.0, 0.4)])
def test_unreachable_target_raises_naming_it(kin, target):
    with pytest.raises(ReachabilityError) as err:
        kin.ik(target)
    msg = str(err.value)
    assert f"({target[0]:.4g}, {target[1]:.4g}, {target[2]:.4g})" in msg
    assert "mm" in msg and err.value.residual_m > 1e-3


def test_static_torque_within_limits_over_the_workspace(kin):
    """Section 2.3.4.1: |tau_static| < tau_limit everywhere in the workspace the dissertation uses."""
    p = Params()
    limits = np.array([p[f"{n}.torque_limit"] for n in kin.joints])
    reached = 0
    worst = np.zeros(4)
    for x in np.arange(-0.30, 0.001, 0.05):
        for y in np.arange(0.0, 0.301, 0.05):
            for z in np.arange(0.15, 0.901, 0.05):
                try:
                    r = kin.ik((x, y, z))
                except ReachabilityError:
                    continue
                reached += 1
                worst = np.maximum(worst, np.abs(kin.static_torque(r.q)))
    assert reached > 300
    assert np.all(worst < limits), (worst, limits)
    assert worst[0] > 15.0  # the grid reaches far out: the check is not vacuous


def test_static_torque_equals_sum_of_weights_times_levers(kin):
    """Independent statics: each joint holds sum m g x lever of the bodies outboard of it."""
    m = kin.model
    rng = np.random.default_rng(7)
    g = np.array([-9.81, 0, 0])
    for _ in range(20):
        q = rng.uniform(kin.lower * 0.5, kin.upper * 0.5)
        theta = kin.full(q)
        d = mujoco.MjData(m)
        d.qpos[:] = theta
        mujoco.mj_kinematics(m, d)
        tau = kin.static_torque(q)
        for k, name in enumerate(kin.joints):
            j = m.joint(name)
            axis, anchor = d.xaxis[j.id], d.xanchor[j.id]
            child = m.jnt_bodyid[j.id]
            bodies = [b for b in range(m.nbody) if b >= child and _is_descendant(m, b, child)]
            moment = sum(np.cross(d.xipos[b] - anchor, m.body_mass[b] * g) for b in bodies)
            assert tau[k] == pytest.approx(-axis @ moment, abs=1e-9)


def _is_descendant(m, b, ancestor):
    while b > 0:
        if b == ancestor:
            return True
        b = m.body_parentid[b]
    return False


def _reference_ik(kin, target, start=None, damping=0.1, max_iterations=100, tolerance_m=1e-3):
    """The DLS iteration of eq. 2.8 written out plainly (every pose recomputed where it is needed): the fixed seeds in
    turn, the joint limits clamped, a solution accepted only with the core and both arms below the line."""
    t = np.asarray(target, float)
    for seed_index, q0 in enumerate(kin._seeds(start)):
        q = q0.copy()
        for it in range(max_iterations + 1):
            try:
                s, J = kin.jacobian(q)
            except ReachabilityError:
                break
            e = t - s
            if np.linalg.norm(e) < tolerance_m:
                theta = kin.full(q)
                f = kin.forward(theta)
                if all(f[k][0] < 0.0 for k in ("theta2", "theta3", "theta4")):
                    return theta, s, it, seed_index
                break
            if it == max_iterations:
                break
            q = np.clip(q + np.linalg.solve(J.T @ J + np.eye(4) * damping**2, J.T @ e), kin.lower, kin.upper)
    return None


def test_ik_is_the_plain_dls_iteration_to_the_last_bit(kin):
    """Kinematics.ik (which reuses the pose its last Jacobian left) returns exactly what the plain iteration returns:
    the same angles, position, iterations and seed, on targets over the workspace, from home and from a start, in the
    front and the rear configuration."""
    for k, n in ((kin, 60), (Kinematics(gripper="rear"), 20)):
        for i, t in enumerate(_admissible_targets(k, n, seed=3)):
            start = None if i % 2 else k.home + 0.2
            r, ref = k.ik(t, start=start), _reference_ik(k, t, start=start)
            assert ref is not None
            theta, s, it, seed_index = ref
            assert np.array_equal(r.theta, theta) and np.array_equal(r.position, s)
            assert (r.iterations, r.seed) == (it, seed_index)
