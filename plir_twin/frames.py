"""The one conversion between frames: the front (global) line frame and the rear frame.

Section 5.1.1.1: front-gripper trajectories use the global frame, origin at the rear
gripper; rear-gripper trajectories use a frame rotated 180 degrees about x with its
origin at the front gripper. Both are line frames (x up, z along the line), so every
MuJoCo model of :mod:`plir_twin.model.mjcf` uses one of them as its world frame.
"""

from __future__ import annotations

import numpy as np

_FLIP = np.array([1.0, -1.0, -1.0])  # rotation by pi about x


def front_to_rear(points, front_gripper_z: float) -> np.ndarray:
    """Points (..., 3) in the front frame -> rear frame (origin at the front gripper at z = front_gripper_z)."""
    p = np.asarray(points, float)
    return (p - np.array([0.0, 0.0, front_gripper_z])) * _FLIP


def rear_to_front(points, front_gripper_z: float) -> np.ndarray:
    """Inverse of :func:`front_to_rear`."""
    p = np.asarray(points, float)
    return p * _FLIP + np.array([0.0, 0.0, front_gripper_z])
