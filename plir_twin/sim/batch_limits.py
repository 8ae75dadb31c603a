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


@numba.njit(cache=CACHE, error_model="numpy")
def _speed_factor(speed, b, rk, V):
    """eq. 2.29's scaling a / c of one sample (:func:`plir_twin.sim.dynamics.speed_scaling`)."""
    if speed <= 0.0:
        return 0.0
    A = V - b * rk
    if abs(A) <= 1e-12:
        return speed / (V / rk)
    a2 = speed * speed
    arg = (a2 * rk) ** 2 + 4.0 * A * a2 * V
    if A > 0.0 or arg >= 0.0:
        return speed / ((-a2 * rk + math.sqrt(arg)) / (2.0 * A))
    return speed / max(b, 1e-9)


@numba.njit(cache=CACHE, error_model="numpy")
def _limits_kernel(tau_sta, tau_dyn, qd, starts, lim, ic, current, battery, limit, out):
    """:func:`plir_twin.sim.dynamics.analyse_limits` sample by sample (eqs. 2.19, 2.21-2.31): ``current``,
    ``battery`` and the speed ``limit`` per sample written, and per candidate c (rows ``starts[c]:starts[c + 1]``)
    ``out[c]`` = the maxima of |tau| / tau_max, |tau_dyn| / its allowance, the speed ratio, the speed factor and the
    battery current."""
    torque, kg, res, V = lim[0], lim[1], lim[2], lim[3]
    for c in range(starts.shape[0] - 1):
        mt, md, ms, mf, mb = 0.0, 0.0, 0.0, 0.0, -np.inf
        for i in range(starts[c], starts[c + 1]):
            tot = ic
            for j in range(tau_sta.shape[1]):
                ts, td = tau_sta[i, j], tau_dyn[i, j]
                cur = abs(ts + td) / kg[j]
                current[i, j] = cur
                tot += cur
                mt = max(mt, abs(ts + td) / torque[j])
                allowed = torque[j] - abs(ts) if np.sign(td) * np.sign(ts) >= 0 else torque[j] + abs(ts)
                md = max(md, abs(td) / max(allowed, 1e-9))
                b = (V[j] - cur * res[j]) / kg[j]
                limit[i, j] = b
                speed = abs(qd[i, j])
                r = speed / b if b > 0.0 else (np.inf if speed > 0.0 or b < 0.0 else 0.0)
                ms = max(ms, min(r, SPEED_RATIO_ABOVE_STALL))
                mf = max(mf, _speed_factor(speed, b, kg[j], V[j]))
            battery[i] = tot
            mb = max(mb, tot)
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


def charges(time_s, battery_current_A, component_current_A: float, starts) -> np.ndarray:
    """J of eq. 2.33 (:func:`plir_twin.sim.dynamics.charge`, no window) of each stacked candidate: (C,) C."""
    t, i = np.asarray(time_s, float), np.asarray(battery_current_A, float) - component_current_A
    starts = np.asarray(starts)
    area = 0.5 * (i[1:] + i[:-1]) * np.diff(t)  # area[k]: samples k and k + 1 (across a boundary: not an interval)
    # each candidate's own n - 1 intervals summed alone, so its J does not depend on the candidates beside it in the
    # batch (np.add.reduceat over a segment that includes the boundary's zero groups the pairwise sum differently)
    trap = np.array([area[s:e - 1].sum() for s, e in zip(starts[:-1], starts[1:])])
    duration = t[starts[1:] - 1] - t[starts[:-1]]
    return trap + component_current_A * duration
