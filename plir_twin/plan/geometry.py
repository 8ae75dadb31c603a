"""The geometry the clearance checks compute over arrays (plan/clearance.py): a segment's exact distance from an
axis-aligned box (a capsule's, less its radius) and stacked 3 x 3 rotations, as (3, 3, N) arrays."""

from __future__ import annotations

import mujoco
import numpy as np


def segment_box_distance(a: np.ndarray, b: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Exact distances (M,) m from segments ``a``-``b`` (M, 3) to axis-aligned boxes of ``centre`` and ``half``-sizes
    (M, 3) (0 where one meets its box; a capsule's is this less its radius). f(t) = |max(|a + t (b - a) - c| - h, 0)|^2,
    t in [0, 1], is convex and quadratic between the t where a coordinate crosses a face's plane: its minimum is the
    least of f at those, the ends and each piece's stationary point (its outside coordinates taken at its middle)."""
    d0, v, h = a - centre, b - a, half[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(-half - d0) / v, (half - d0) / v], axis=1)  # (M, 6): a coordinate on a face's plane
        ends = np.zeros((len(a), 1))
        knots = np.sort(np.concatenate([ends, np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0), ends + 1.0], axis=1), axis=1)
        mid = 0.5 * (knots[:, 1:] + knots[:, :-1])  # (M, 7) the pieces' middles
        p = d0[:, None, :] + mid[..., None] * v[:, None, :]
        side = np.where(p > h, 1.0, np.where(p < -h, -1.0, 0.0))  # each coordinate above, below or inside the box
        offset, vv = np.where(side != 0.0, d0[:, None, :] - side * h, 0.0), np.where(side != 0.0, v[:, None, :], 0.0)
        den = (vv * vv).sum(axis=-1)  # f = sum over the outside coordinates of (offset + t v)^2 on each piece
        stat = np.clip(np.where(den > 0.0, -(offset * vv).sum(axis=-1) / den, mid), knots[:, :-1], knots[:, 1:])
    t = np.concatenate([knots, stat], axis=1)  # (M, 15)
    q = np.abs(d0[:, None, :] + t[..., None] * v[:, None, :]) - h
    return np.sqrt((np.maximum(q, 0.0) ** 2).sum(axis=-1).min(axis=1))


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (3, 3, N) about the unit ``axis`` (3,) by ``angle`` (N,) rad (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3)[:, :, None] + K[:, :, None] * np.sin(angle) + (K @ K)[:, :, None] * (1.0 - np.cos(angle))


def _rot(R: np.ndarray, v) -> np.ndarray:
    """R v of rotations (3, 3, N) and one vector (3,): (3, N)."""
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def _matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B of (3, 3, N) stacks (B may be (3, 3, 1)): (3, 3, N)."""
    return A[:, 0, None] * B[0] + A[:, 1, None] * B[1] + A[:, 2, None] * B[2]


def _quat_mat(quat) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, float))
    return out.reshape(3, 3)
