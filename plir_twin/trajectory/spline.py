"""B-spline joint trajectories (Sections 2.3.1-2.3.4): knot vectors, interpolation, time scaling.

Symbols (Nomenclature): ``t_wp`` waypoint times, ``r`` interval times (eq. 4.1),
``kappa`` the unscaled final time (eq. 2.15), ``lam`` the time-scaling factor with
scaled knots ``u = u' / lam`` (eq. 2.20). Angles in radians, times in seconds.

One spline carries all joints: a :class:`scipy.interpolate.BSpline` with vector-valued
coefficients of shape ``(m + 1, n_joints)``, so every joint shares the common knot vector
``u`` exactly as in the dissertation's application. scipy's B-spline machinery (de Boor
evaluation, derivatives) replaces a hand-written Cox-de Boor recursion (eqs. 2.12-2.14).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from plir_twin.exceptions import ScenarioError

#: Unscaled final time t'_wp_n (Section 2.3.4: 100 ms makes the first pass exceed a limit).
KAPPA_S = 0.1
DEGREES = (3, 5)


def unscaled_waypoint_times(n_intervals: int, kappa: float = KAPPA_S) -> np.ndarray:
    """Equally spaced t'_i = i / n * kappa, i = 0..n (eq. 2.15)."""
    if n_intervals < 1:
        raise ScenarioError("a trajectory needs at least two waypoints (one interval)")
    return np.arange(n_intervals + 1) / n_intervals * kappa


def waypoint_times(intervals) -> np.ndarray:
    """Waypoint times from interval times r_i = t_{i+1} - t_i (eq. 4.1), starting at 0."""
    r = np.asarray(intervals, float)
    if r.ndim != 1 or r.size < 1:
        raise ScenarioError("interval_times must be a non-empty list")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        bad = int(np.flatnonzero(~np.isfinite(r) | (r <= 0))[0])
        raise ScenarioError(f"interval_times[{bad}] must be a positive number of seconds, got {r[bad]}")
    with np.errstate(over="ignore"):
        t = np.concatenate(([0.0], np.cumsum(r)))
    if not np.isfinite(t[-1]):
        raise ScenarioError(f"interval_times: their sum overflows ({r.tolist()} s)")
    return t


def knot_vector(t_wp, degree: int) -> np.ndarray:
    """Knot vector u of eq. 2.10 (odd degree) or eq. 2.11 (even degree).

    Odd: t_0 and t_n repeated d + 1 times around the interior waypoint times.
    Even: t_0 and t_n repeated d + 1 times around the interval midpoints.
    """
    t = np.asarray(t_wp, float)
    d = int(degree)
    inner = t[1:-1] if d % 2 == 1 else (t[:-1] + t[1:]) / 2.0
    return np.concatenate((np.full(d + 1, t[0]), inner, np.full(d + 1, t[-1])))


def _waypoint_arrays(t_wp, theta_wp) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_wp, float)
    y = np.asarray(theta_wp, float)
    if y.ndim == 1:
        y = y[:, None]
    if t.ndim != 1 or t.size < 2 or y.shape[0] != t.size:
        raise ScenarioError(f"need matching waypoint times and angles, got {t.shape} and {y.shape}")
    return t, y


def interpolate(t_wp, theta_wp, degree: int = 5) -> BSpline:
    """Interpolating B-spline through joint waypoints ``theta_wp`` (n + 1, J) at ``t_wp`` (n + 1,).

    Zero velocity at both ends; for degree 5 also zero acceleration (degree 3 cannot have
    both: the start/end torque shock of Figure 2.9). With the knots of eq. 2.10 the
    d - 1 end conditions make the collocation system square.
    """
    if degree not in DEGREES:
        raise ScenarioError(f"spline degree must be 3 or 5, got {degree}")
    t, y = _waypoint_arrays(t_wp, theta_wp)
    if np.any(np.diff(t) <= 0):
        raise ScenarioError("waypoint times must increase strictly")
    zero = np.zeros(y.shape[1])
    ends = [(1, zero)] if degree == 3 else [(1, zero), (2, zero)]
    try:
        return make_interp_spline(t, y, k=degree, t=knot_vector(t, degree), bc_type=(ends, ends))
    except (ValueError, np.linalg.LinAlgError) as exc:  # scipy's collocation overflows for absurd waypoint times
        raise ScenarioError(f"interpolating spline of degree {degree} through waypoint times {t[0]:g}..{t[-1]:g} s "
                            f"has no finite solution ({exc}): check interval_times") from None


def approximate(t_wp, theta_wp, degree: int = 5) -> BSpline:
    """Approximating B-spline: the waypoints are the control points (Section 2.3.2, Figure 2.8).

    With the knots of eq. 2.10 a spline of degree d has n + d control points; the first and
    last waypoints are repeated (d + 1) / 2 times, which pins the curve to them with zero
    velocity (and, for degree 5, zero acceleration) at the ends. The intermediate waypoints
    pull the curve towards them without being passed through, so it cuts corners.
    """
    if degree not in DEGREES:
        raise ScenarioError(f"spline degree must be 3 or 5, got {degree}")
    t, y = _waypoint_arrays(t_wp, theta_wp)
    e = (degree + 1) // 2
    c = np.concatenate((np.repeat(y[:1], e, axis=0), y[1:-1], np.repeat(y[-1:], e, axis=0)))
    return BSpline(knot_vector(t, degree), c, degree, extrapolate=False)


def fit(t_wp, theta_wp, degree: int = 5, method: str = "interpolate") -> BSpline:
    """:func:`interpolate` (the default, Section 2.3.2) or :func:`approximate`."""
    if method == "interpolate":
        return interpolate(t_wp, theta_wp, degree)
    if method == "approximate":
        return approximate(t_wp, theta_wp, degree)
    raise ScenarioError(f"spline fit must be 'interpolate' or 'approximate', got {method!r}")


def scale_time(spline: BSpline, lam: float) -> BSpline:
    """The same path with its knot vector divided by ``lam`` (eq. 2.20): velocities x lam, accelerations x lam^2."""
    if not lam > 0:
        raise ScenarioError(f"spline time scaling: the factor lambda must be a positive number, got {lam}")
    return BSpline(spline.t / lam, spline.c, spline.k, extrapolate=False)


def evaluate(spline: BSpline, times, derivatives: int = 3) -> list[np.ndarray]:
    """Angle and its first ``derivatives`` time derivatives at ``times``: [theta, dtheta, ddtheta, jerk, ...]."""
    ts = np.clip(np.asarray(times, float), spline.t[0], spline.t[-1])
    return [spline(ts, nu) for nu in range(derivatives + 1)]
