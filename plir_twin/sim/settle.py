"""The settled charge of a closed-loop record: what a manoeuvre costs until the robot is ready for its next step (issue 28, item 5).

J (eq. 2.33) integrates the battery current over the command's window only; on the closed loop the lag of a command
the robot cannot follow, and the current that catches it up, fall after the window. The settled charge (C) closes
that gap: Q_settled = J over (t_a, t_s), t_s the first instant from which the detached gripper's centre stays within
:data:`FINAL_POSITION_TOL_M` (m) of the final waypoint and the trailing-mean battery current (:data:`CURRENT_WINDOW_S`)
has fallen to the holding current (:data:`HOLD_REFERENCE_S`, :data:`CURRENT_TOL_A`), never before the window's end t_b.
The lag at t_b: the gripper centre's distance from the final waypoint (m) and the largest joint error (rad).

J stays what every figure compared with the dissertation uses; the settled charge is an extra field of a closed-loop
record's summary (``settle``) and what :mod:`plir_twin.optimise.online` minimises. The definition in full, and why not
"J plus the excess over the holding current": docs/closed-loop.md#the-settled-charge-simsettlepy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plir_twin.sim.dynamics import charge

#: The gripper centre within this distance of the final waypoint counts as there (m). Chosen: half the bundled
#: scenarios' smallest clearance (1 cm, clamp.toml); the PID takes the clamp's time-scaled command there 0.3-0.4 s
#: after its window (7.7 mm of lag at its end) and to 0.7 mm by the end of the 2 s hold.
FINAL_POSITION_TOL_M = 0.005
#: The holding current is the battery current averaged over the record's last HOLD_REFERENCE_S (s).
HOLD_REFERENCE_S = 0.5
#: The current is judged on its mean over this trailing window (s; ten 15 ms frames), not sample by sample.
CURRENT_WINDOW_S = 0.15
#: The trailing mean at most this above the holding current counts as fallen to it (A), or two standard errors of the
#: hold's fluctuation over the window, whichever is larger. Once only: the PID's integrator winds up against gravity and
#: friction through the hold (the clamp's current climbs from 4.1 to about 6 A over it), which is holding, not catching up.
CURRENT_TOL_A = 0.25
#: A lag at the window's end beyond this (m) makes an optimised result not successful: the scenarios' smallest
#: clearance, beyond which the arm is where the clearance was not computed for.
LAG_TOL_M = 0.01


@dataclass(frozen=True)
class Settled:
    """The settled charge of one closed-loop record (module docstring)."""

    charge_C: float  # Q_settled: J over (t_a, t_s), C
    time_s: float  # t_s - t_b: how long after the window the robot settled (s; 0 when settled at the window's end)
    settled: bool  # False when the gripper is outside the tolerance at the record's end, or the current never fell (t_s: the end)
    lag_m: float  # gripper centre from the final waypoint at t_b (m)
    lag_rad: float  # the largest joint error against the final commanded angles at t_b (rad)
    holding_current_A: float  # the battery current's mean over the last HOLD_REFERENCE_S (A)

    def as_dict(self) -> dict:
        return {"charge_C": self.charge_C, "time_s": self.time_s, "settled": self.settled, "lag_m": self.lag_m,
                "lag_rad": self.lag_rad, "holding_current_A": self.holding_current_A}


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D float array, its numbers (the same partition, the mean of the two middle values of
    an even count, NaN where there is a NaN) without its general machinery."""
    n = len(x)
    h = n // 2
    part = np.partition(x, [h - 1, h, -1] if n % 2 == 0 else [h, -1])
    if part[-1] != part[-1]:  # NaN partitions last
        return float("nan")
    return float(0.0 + part[h]) if n % 2 else float((0.0 + part[h - 1] + part[h]) / 2.0)  # np.mean's sum starts at 0.0


def _mean_std(x: np.ndarray) -> tuple[float, float]:
    """``(x.mean(), x.std())`` of a non-empty 1-D float64 array, numpy's numbers (its reductions and operations in its
    order: the sum over n, then the mean square of the deviations from it, its root) without its general machinery."""
    n = len(x)
    mean = np.add.reduce(x) / n
    dev = x - mean
    dev *= dev
    return float(mean), math.sqrt(float(np.add.reduce(dev)) / n)


def _trailing_mean(x: np.ndarray, w: int) -> np.ndarray:
    """The mean of each sample of ``x`` (1-D) and the up to ``w - 1`` before it: ``(c[j] - c[j - n]) / n`` with ``c`` the
    cumulative sum from 0 and ``n = min(j, w)`` for the j-th sample (1-based), computed on slices instead of a gather."""
    c = np.concatenate(([0.0], np.cumsum(x)))  # c[j]: the sum of the first j samples
    out = np.empty(len(x))
    h = min(w, len(x))
    out[:h] = (c[1:h + 1] - c[0]) / np.arange(1, h + 1)  # j <= w: over all j so far
    out[h:] = (c[w + 1:] - c[1:max(1, len(c) - w)]) / w  # j > w: over the last w
    return out


def _last_outside(ok: np.ndarray) -> int:
    """Index of the first sample from which ``ok`` holds to the end (len(ok) when its last sample fails)."""
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1]) + 1


def frame_step(time_s) -> float:
    """The sampling step :func:`settled_charge` judges the trailing window by: the median of the time steps (s), 1.0 for a
    single sample."""
    t = np.asarray(time_s, float)
    return _median(np.diff(t)) if len(t) > 1 else 1.0


def settled_charge(time_s, battery_current_A, gripper_path_m, final_waypoint_m, theta, final_theta, window_s: tuple[float, float],
                   component_current_A: float, frame_s: float | None = None) -> Settled:
    """The settled charge (module docstring) of sampled signals: ``time_s`` (K,), ``battery_current_A`` (K,) with I_C
    included, ``gripper_path_m`` (K, 3) the detached gripper centre, ``final_waypoint_m`` (3,), ``theta`` (K, 4) link
    angles and ``final_theta`` (4,) the final commanded angles (rad), ``window_s`` the command's (t_a, t_b);
    ``frame_s``: :func:`frame_step` of ``time_s`` where the caller keeps it (the closed loop's, per record length)."""
    t = np.asarray(time_s, float)
    i = np.asarray(battery_current_A, float)
    ta, tb = map(float, window_s)
    frame = frame_step(t) if frame_s is None else frame_s
    w = max(1, int(round(CURRENT_WINDOW_S / frame)))
    first = int(np.searchsorted(t, tb + 1e-12, side="right"))  # the first sample after t_b
    trailing = np.full(len(t), np.inf)  # the mean over the last w samples after t_b (fewer just after it)
    trailing[first:] = _trailing_mean(i[first:], w)
    ref = t >= t[-1] - HOLD_REFERENCE_S - 1e-12
    hold, spread = _mean_std(i[ref])
    tol = max(CURRENT_TOL_A, 2.0 * spread / math.sqrt(w))
    d = np.asarray(gripper_path_m, float) - np.asarray(final_waypoint_m, float)
    miss = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm(d, axis=1), its own operations
    after = t >= tb - 1e-12
    k_pos = _last_outside(miss <= FINAL_POSITION_TOL_M)
    fallen = trailing <= hold + tol
    k_cur = int(np.argmax(fallen)) if fallen.any() else len(t)
    k = max(k_pos, k_cur, int(np.argmax(after)))
    settled = k < len(t)
    ts = float(t[min(k, len(t) - 1)])
    kb = min(int(np.searchsorted(t, tb - 1e-12)), len(t) - 1)
    lag_rad = float(np.abs(np.asarray(theta, float)[kb] - np.asarray(final_theta, float)).max())
    return Settled(charge(t, i, component_current_A, (ta, max(ts, tb))), max(0.0, ts - tb), bool(settled), float(miss[kb]), lag_rad, hold)


def settle_of(record) -> dict:
    """A record's stored settled-charge block (:meth:`Settled.as_dict`): a closed-loop record's ``closed_loop.settle``;
    {} for a record without one (an ID-model record, or None)."""
    info = getattr(record, "closed_loop", None)
    return (info.settle or {}) if info is not None else {}


def settle(record, component_current_A: float) -> Settled:
    """The settled charge of a closed-loop :class:`~plir_twin.sim.record.TrajectoryRecord` (its window, gripper path,
    link angles and battery current; I_C = ``component_current_A``)."""
    if record.trajectory_window_s is None:
        raise ValueError("the settled charge needs a closed-loop record (one with a trajectory window and a final hold)")
    return settled_charge(record.time_s, record.battery_current, record.ee_path, record.waypoints[-1], record.theta,
                          record.command.waypoint_q[-1], record.trajectory_window_s, component_current_A)
