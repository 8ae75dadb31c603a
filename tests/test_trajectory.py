import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.model.kinematics import Kinematics
from plir_twin.trajectory.spline import (
    interpolate,
    knot_vector,
    scale_time,
    unscaled_waypoint_times,
    waypoint_times,
)

# Section 2.3.3's four waypoints (Figures 2.9/2.10)
WAYPOINTS = [(0, 0, 0.2), (0, 0.1, 0.4), (0, 0.1, 0.6), (0, 0, 0.8)]


@pytest.fixture(scope="module")
def joint_waypoints():
    k = Kinematics()
    q, out = None, []
    for w in WAYPOINTS:
        r = k.ik(w, start=q)
        q = r.q
        out.append(r.q)
    return np.array(out)


def test_unscaled_times_eq_2_15():
    np.testing.assert_allclose(unscaled_waypoint_times(3), [0, 0.1 / 3, 0.2 / 3, 0.1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(waypoint_times([1.2, 0.7]), [0, 1.2, 1.9])
    with pytest.raises(ScenarioError, match=r"interval_times\[1\] must be a positive"):
        waypoint_times([1.0, 0.0])


def test_knot_vectors_eq_2_10_and_2_11():
    t = [0.0, 1.0, 3.0, 4.0]
    np.testing.assert_array_equal(knot_vector(t, 5), [0] * 6 + [1, 3] + [4] * 6)
    np.testing.assert_array_equal(knot_vector(t, 3), [0] * 4 + [1, 3] + [4] * 4)
    np.testing.assert_array_equal(knot_vector(t, 4), [0] * 5 + [0.5, 2.0, 3.5] + [4] * 5)


@pytest.mark.parametrize("degree", [3, 5])
def test_interpolation_passes_waypoints_with_zero_end_velocity(joint_waypoints, degree):
    t = unscaled_waypoint_times(len(WAYPOINTS) - 1)
    s = interpolate(t, joint_waypoints, degree)
    np.testing.assert_allclose(s(t), joint_waypoints, atol=1e-9, rtol=0)
    np.testing.assert_allclose(s(t[[0, -1]], 1), 0.0, atol=1e-9)
    acc_ends = np.abs(s(t[[0, -1]], 2))
    if degree == 5:
        assert acc_ends.max() < 1e-6
    else:
        assert acc_ends.max() > 1.0  # the cubic's start/end shock (Figure 2.9)


@pytest.mark.parametrize("degree", [3, 5])
def test_derivatives_continuous_at_knots(joint_waypoints, degree):
    t = waypoint_times([0.8, 0.5, 1.1])
    s = interpolate(t, joint_waypoints, degree)
    eps = 1e-7
    jumps = []
    for knot in t[1:-1]:
        for nu in range(degree):  # derivatives 0 .. d-1 are continuous
            left, right = s(knot - eps, nu), s(knot + eps, nu)
            scale = 1.0 + np.abs(s(knot, nu + 1)).max()
            assert np.abs(left - right).max() < 10 * eps * scale, (knot, nu)
        jumps.append(np.abs(s(knot - eps, degree) - s(knot + eps, degree)).max())
    # the check resolves a discontinuity: the d-th derivative of a degree-d spline does jump at the knots
    assert max(jumps) > 1e3 * 10 * eps


def test_scaling_knots_scales_derivatives_exactly(joint_waypoints):
    t = unscaled_waypoint_times(3)
    s = interpolate(t, joint_waypoints, 5)
    lam = 0.0437
    s2 = scale_time(s, lam)
    tt = np.linspace(0, t[-1], 57)
    np.testing.assert_allclose(s2(tt / lam), s(tt), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s2(tt / lam, 1), lam * s(tt, 1), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(s2(tt / lam, 2), lam**2 * s(tt, 2), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s2(tt / lam, 3), lam**3 * s(tt, 3), rtol=1e-9, atol=1e-8)


def test_bad_degree():
    with pytest.raises(ScenarioError, match="degree must be 3 or 5"):
        interpolate([0, 1], [[0.0], [1.0]], 4)


@pytest.mark.parametrize("degree", [3, 5])
def test_approximation_pins_the_ends_and_cuts_corners(joint_waypoints, degree):
    from plir_twin.trajectory.spline import approximate

    t = unscaled_waypoint_times(len(WAYPOINTS) - 1)
    s = approximate(t, joint_waypoints, degree)
    np.testing.assert_allclose(s(t[[0, -1]]), joint_waypoints[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(s(t[[0, -1]], 1), 0.0, atol=1e-9)
    if degree == 5:
        np.testing.assert_allclose(s(t[[0, -1]], 2), 0.0, atol=1e-6)
    # intermediate waypoints are approximated, not passed (Figure 2.8)
    assert np.abs(s(t[1:-1]) - joint_waypoints[1:-1]).max() > 1e-3
