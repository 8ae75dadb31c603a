"""Front <-> rear line frames (Section 5.1.1.1): the rear frame is the global (front) frame rotated
180 degrees about x, with its origin at the front gripper."""

import math

import numpy as np
import pytest

from plir_twin.frames import front_to_rear, rear_to_front
from plir_twin.model.kinematics import Kinematics

ZF = 0.15  # front gripper at the home spacing (Section 3.2.1)


def test_known_points_by_hand():
    # a point (x, y, z) goes to (x, -y, -(z - z_f)): x (up) is kept, y and z flip about the front gripper
    np.testing.assert_allclose(front_to_rear([0.1, 0.2, 0.5], ZF), [0.1, -0.2, -0.35], atol=1e-15)
    np.testing.assert_allclose(front_to_rear([-0.3, 0.0, 0.0], ZF), [-0.3, 0.0, 0.15], atol=1e-15)
    np.testing.assert_allclose(rear_to_front([0.1, -0.2, -0.35], ZF), [0.1, 0.2, 0.5], atol=1e-15)


def test_the_grippers_swap_places():
    """The front gripper is the rear frame's origin; the rear gripper (global origin) lies z_f ahead along its line."""
    np.testing.assert_allclose(front_to_rear([0.0, 0.0, ZF], ZF), [0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(front_to_rear([0.0, 0.0, 0.0], ZF), [0.0, 0.0, ZF], atol=1e-15)


def test_twice_is_identity_and_the_inverse_is_the_same_map():
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(front_to_rear(front_to_rear(p, ZF), ZF), p, atol=1e-15)
    np.testing.assert_allclose(rear_to_front(front_to_rear(p, 0.37), 0.37), p, atol=1e-15)
    np.testing.assert_allclose(rear_to_front(p, 0.37), front_to_rear(p, 0.37), atol=1e-15)  # a half turn is its own inverse


def test_it_is_a_proper_rotation_keeping_gravity():
    """Directions (differences of points) transform by diag(1, -1, -1): det +1, x (up, -gravity) unchanged."""
    e = np.eye(3)
    R = np.stack([front_to_rear(v, ZF) - front_to_rear(np.zeros(3), ZF) for v in e], axis=1)
    np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    a, b = np.array([0.1, 0.2, 0.3]), np.array([-0.4, 0.5, 0.25])
    o = front_to_rear(np.zeros(3), ZF)
    np.testing.assert_allclose(np.cross(front_to_rear(a, ZF) - o, front_to_rear(b, ZF) - o), front_to_rear(np.cross(a, b), ZF) - o, atol=1e-15)


def test_shapes_broadcast():
    p = np.zeros((2, 4, 3))
    out = front_to_rear(p, ZF)
    assert out.shape == (2, 4, 3)
    np.testing.assert_allclose(out[..., 2], ZF)
    assert front_to_rear([(0, 0, 0), (0, 0, 1)], 0.5).tolist() == [[0, 0, 0.5], [0, 0, -0.5]]


def test_the_rear_models_frame_is_the_front_models_frame_converted():
    """The rear model's world is the rear frame: its home pose, converted to the global frame with the front
    gripper at z_f = home_spacing, puts the rear gripper at the global origin, the rear chain's joint anchors on
    the front chain's (in reverse order) and the core joint at (-arm cos a, 0, z_f / 2) by hand (home_angles:
    sin a = (core_length - spacing) / (2 arm_length))."""
    front, rear = Kinematics(gripper="front"), Kinematics(gripper="rear")
    fr = rear.forward(rear.full(rear.home))
    ff = front.forward(front.full(front.home))
    zf = ff["detached_gripper"][2]
    assert zf == pytest.approx(0.15, abs=1e-12)
    np.testing.assert_allclose(rear_to_front(fr["detached_gripper"], zf), [0.0, 0.0, 0.0], atol=1e-12)
    # joint anchors of the rear chain, in the global frame, are the front chain's in reverse order
    for k_rear, k_front in (("theta2", "theta4"), ("theta4", "theta2")):
        np.testing.assert_allclose(rear_to_front(fr[k_rear], zf), ff[k_front], atol=1e-12)
    a = math.asin((0.26 - 0.15) / 0.72)
    np.testing.assert_allclose(rear_to_front(fr["theta3"], zf), [-0.36 * math.cos(a), 0.0, 0.075], atol=1e-12)
