"""The limits and charges of the ID model over arrays (issue 28, item 2): :func:`plir_twin.sim.dynamics.analyse_limits`
(eqs. 2.19, 2.21-2.31) and :func:`plir_twin.sim.dynamics.charge` (eq. 2.33) of a generation's candidates stacked on
one axis, candidate c the rows ``starts[c]:starts[c + 1]``, as :class:`plir_twin.sim.batch_dynamics.BatchID` computes
them: docs/trajectories.md#the-id-model-over-arrays-simbatch_dynamicspy.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from plir_twin.sim.dynamics import SPEED_RATIO_ABOVE_STALL, Limits
from plir_twin.trajectory.batch_spline import CACHE

#: the samples go through in chunks of LANES, each joint's over the lanes in straight code with no branch (both sides
#: of each choice computed, one kept), which the compiler vectorises; rows of the work array W (R_ * LANES,)
LANES = 128
R_TS, R_TD, R_SP, R_CUR, R_LIM, R_TOT, R_MT, R_MD, R_MS, R_MF = range(10)


@numba.njit(cache=CACHE, error_model="numpy", inline="always")
def _speed_factor(speed, b, rk, V):
    """eq. 2.29's scaling a / c of one sample (:func:`plir_twin.sim.dynamics.speed_scaling`), every branch's value
    computed and one chosen (the divisions by a zero A or the root of a negative give inf or nan, never chosen)."""
    A = V - b * rk
    a2 = speed * speed
    arg = (a2 * rk) ** 2 + 4.0 * A * a2 * V
    quad = speed / ((-a2 * rk + math.sqrt(arg)) / (2.0 * A))
    f = quad if (A > 0.0) | (arg >= 0.0) else speed / max(b, 1e-9)
    f = speed / (V / rk) if abs(A) <= 1e-12 else f
    return f if speed > 0.0 else 0.0


@numba.njit(cache=CACHE, error_model="numpy")
def _limits_lanes(W, n, torque, kg, res, V):
    """One joint's limits at lanes 0..n-1 of ``W`` (its torques and speed in rows R_TS, R_TD, R_SP): its current and
    speed limit into rows R_CUR, R_LIM, the current added to R_TOT, its ratios into the running maxima R_MT..R_MF."""
    L = LANES
    for k in range(n):
        ts, td, speed = W[R_TS * L + k], W[R_TD * L + k], W[R_SP * L + k]
        cur = abs(ts + td) / kg
        W[R_CUR * L + k] = cur
        W[R_TOT * L + k] += cur
        W[R_MT * L + k] = max(W[R_MT * L + k], abs(ts + td) / torque)
        same = ((td >= 0.0) & (ts >= 0.0)) | ((td <= 0.0) & (ts <= 0.0))  # sign(td) sign(ts) >= 0
        allowed = torque - abs(ts) if same else torque + abs(ts)
        W[R_MD * L + k] = max(W[R_MD * L + k], abs(td) / max(allowed, 1e-9))
        b = (V - cur * res) / kg
        W[R_LIM * L + k] = b
        r = speed / b if b > 0.0 else (np.inf if (speed > 0.0) | (b < 0.0) else 0.0)
        W[R_MS * L + k] = max(W[R_MS * L + k], min(r, SPEED_RATIO_ABOVE_STALL))
        W[R_MF * L + k] = max(W[R_MF * L + k], _speed_factor(speed, b, kg, V))


@numba.njit(cache=CACHE, error_model="numpy")
def _limits_kernel(tau_sta, tau_dyn, qd, starts, lim, ic, current, battery, limit, out):
    """:func:`plir_twin.sim.dynamics.analyse_limits` sample by sample (eqs. 2.19, 2.21-2.31): ``current``,
    ``battery`` and the speed ``limit`` per sample written, and per candidate c (rows ``starts[c]:starts[c + 1]``)
    ``out[c]`` = the maxima of |tau| / tau_max, |tau_dyn| / its allowance, the speed ratio, the speed factor and the
    battery current. Each sample's maxima over its joints first (per lane), then each candidate's over its samples."""
    torque, kg, res, V = lim[0], lim[1], lim[2], lim[3]
    N, nj, L = tau_sta.shape[0], tau_sta.shape[1], LANES
    W = np.zeros(10 * L)
    per = np.empty((4, N))  # each sample's maxima over the joints
    for c0 in range(0, N, L):
        n = min(L, N - c0)
        W[R_TOT * L:] = 0.0
        W[R_TOT * L:(R_TOT + 1) * L] = ic
        for j in range(nj):
            for k in range(n):
                W[R_TS * L + k], W[R_TD * L + k], W[R_SP * L + k] = tau_sta[c0 + k, j], tau_dyn[c0 + k, j], abs(qd[c0 + k, j])
            _limits_lanes(W, n, torque[j], kg[j], res[j], V[j])
            for k in range(n):
                current[c0 + k, j], limit[c0 + k, j] = W[R_CUR * L + k], W[R_LIM * L + k]
        for k in range(n):
            battery[c0 + k] = W[R_TOT * L + k]
            for r in range(4):
                per[r, c0 + k] = W[(R_MT + r) * L + k]
    for c in range(starts.shape[0] - 1):
        mt, md, ms, mf, mb = 0.0, 0.0, 0.0, 0.0, -np.inf
        for i in range(starts[c], starts[c + 1]):
            mt, md, ms, mf, mb = max(mt, per[0, i]), max(md, per[1, i]), max(ms, per[2, i]), max(mf, per[3, i]), max(mb, battery[i])
        out[c, 0], out[c, 1], out[c, 2], out[c, 3], out[c, 4] = mt, md, ms, mf, mb


def analyse_limits_batch(tau_static, tau_dynamic, theta_dot, limits: Limits, starts, packed=None) -> dict:
    """:func:`plir_twin.sim.dynamics.analyse_limits` (the ID model's currents, eqs. 2.19, 2.21-2.31) of stacked
    candidates: arrays (N, joints), candidate c the rows ``starts[c]:starts[c + 1]``; ``ratio`` and ``factor`` hold
    (C,) arrays, the per-sample arrays stay stacked. ``packed``: the limits as :class:`BatchID` keeps them."""
    if packed is None:
        packed = np.array([limits.torque_Nm, limits.motor_constant * limits.gear, limits.resistance, limits.supply_voltage], float)
    ts, td, w = (np.ascontiguousarray(a, float) for a in (tau_static, tau_dynamic, theta_dot))
    n, nc = ts.shape[0], len(starts) - 1
    current, battery, limit, mx = np.empty_like(ts), np.empty(n), np.empty_like(ts), np.empty((nc, 5))
    _limits_kernel(ts, td, w, np.asarray(starts, np.int64), packed, float(limits.component_current_A), current, battery, limit, mx)
    ratio_current = mx[:, 4] / limits.peak_current_A
    return {
        "ratio": {"torque": mx[:, 0], "speed": mx[:, 2], "current": ratio_current},
        "factor": {"torque": np.sqrt(mx[:, 1]), "speed": mx[:, 3], "current": np.sqrt(ratio_current)},
        "current": current, "battery_current": battery, "speed_limit": limit,
    }


@numba.njit(cache=CACHE, error_model="numpy")
def _charges_kernel(t, i, ic, starts, out):
    """out[c] = J of eq. 2.33 of candidate c (rows ``starts[c]:starts[c + 1]`` of the times ``t`` (s) and battery
    currents ``i`` (A)): its trapezoids of i - ic summed in order, alone (so the same bits wherever it sits in a
    batch), plus ic times its duration."""
    for c in range(starts.shape[0] - 1):
        s, e = starts[c], starts[c + 1]
        trap = 0.0
        for k in range(s, e - 1):
            trap += 0.5 * ((i[k + 1] - ic) + (i[k] - ic)) * (t[k + 1] - t[k])
        out[c] = trap + ic * (t[e - 1] - t[s])


def charges(time_s, battery_current_A, component_current_A: float, starts) -> np.ndarray:
    """J of eq. 2.33 (:func:`plir_twin.sim.dynamics.charge`, no window) of each stacked candidate: (C,) C."""
    t, i = np.ascontiguousarray(time_s, float), np.ascontiguousarray(battery_current_A, float)
    starts = np.ascontiguousarray(starts, np.int64)
    out = np.empty(len(starts) - 1)
    _charges_kernel(t, i, float(component_current_A), starts, out)
    return out
