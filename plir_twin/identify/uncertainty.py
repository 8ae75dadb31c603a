"""What a fit to lab logs determines: 95% intervals from cost profiles, identifiability, each solver's resolution.

At the estimate a forward-difference Jacobian (one batch) gives the identifiability checks and a cost profile along
each parameter (one batch) the intervals (Laplace: variance 2 s^2 / k from the profile's curvature k, s^2 from the
residual with its autocorrelation). docs/identification.md, "Confidence intervals", has the detail.
"""

from __future__ import annotations

import math

import numpy as np

from plir_twin.identify.evidence import SignalQuality, static_friction_reason
from plir_twin.identify.log_residuals import LogResiduals, robust_cost
from plir_twin.params import Params
from plir_twin.sim.logs import LabLog

SOLVERS = ("least_squares", "pattern")
DEFAULT_SOLVER = "pattern"  # least_squares was not as good on experiments/identify_lab.py (docs/identification.md)
PATTERN_STEP_MIN = 0.01  # the pattern search's finest step, relative to the start values: its resolution
LS_XTOL = 1e-4  # least_squares' step tolerance (x is relative to the start values)
# least_squares' resolution, relative to the start values: ten times its step tolerance, because with a
# finite-difference Jacobian it converges linearly and its last step under-states how far the minimum is
# (measured on tests/test_identify.py's five-parameter noise-free log: up to 2.5e-4 off at 1e-4 steps)
LS_RESOLUTION = 10 * LS_XTOL


def _autocorrelation_factor(problem: LogResiduals, r: np.ndarray, max_lag: int = 50) -> float:
    """1 + 2 sum_k rho_k of the residual series (per signal, averaged): how many consecutive frames
    one independent sample is worth."""
    factors = []
    for _, block in problem.blocks(r):
        K = len(block)
        for k in range(block.shape[1]):
            s = block[:, k] - block[:, k].mean()
            var = float(s @ s)
            if var <= 0 or K < 4:
                continue
            L = min(max_lag, K // 4)
            rho = np.array([float(s[:-lag] @ s[lag:]) / var for lag in range(1, L + 1)])
            # sum until the autocorrelation first drops below zero (the usual truncation)
            neg = np.flatnonzero(rho <= 0)
            rho = rho[: neg[0]] if len(neg) else rho
            factors.append(1.0 + 2.0 * float(rho.sum()))
    return float(np.median(factors)) if factors else 1.0


PROFILE_STEPS = (-0.2, -0.1, -0.05, 0.05, 0.1, 0.2)  # of the start value
PROFILE_SPAN = 0.2


def _profiles(problem: LogResiduals, x, lb, ub, c0: float) -> list[tuple[float, float]]:
    """Per parameter: (curvature, vertex offset) of a parabola fitted to the robust cost at the
    estimate and at PROFILE_STEPS along that parameter alone (all points in one batch)."""
    n = len(x)
    pts, where = [], []
    for i in range(n):
        for d in PROFILE_STEPS:
            y = x.copy()
            y[i] = np.clip(x[i] + d, lb[i], ub[i])
            if y[i] != x[i]:
                pts.append(y)
                where.append((i, y[i] - x[i]))
    costs = [robust_cost(r) for r in problem.residuals_many(pts)] if pts else []
    out = []
    for i in range(n):
        d = [0.0] + [dd for (k, dd), c in zip(where, costs) if k == i and math.isfinite(c)]
        c = [c0] + [c for (k, _), c in zip(where, costs) if k == i and math.isfinite(c)]
        if len(d) < 3:
            out.append((0.0, 0.0))
            continue
        A = np.column_stack([np.ones(len(d)), d, 0.5 * np.square(d)])
        a, b, k = np.linalg.lstsq(A, np.array(c), rcond=None)[0]
        out.append((float(k), float(-b / k) if k > 0 else 0.0))
    return out


def _unidentifiable_reason(i: int, names, zero: np.ndarray, null_dirs: np.ndarray, curvature: float, vertex: float, v: float, sd: float) -> str:
    """Why parameter ``i`` is not identifiable ("" when it is)."""
    reason = ""
    if zero[i]:
        reason = "the logs do not depend on it (zero sensitivity: the joint does not move or the effect is absent)"
    elif len(null_dirs) and np.abs(null_dirs[:, i]).max() > 0.3:
        partners = [names[k] for k in np.argsort(-np.abs(null_dirs[0]))[:3] if k != i and abs(null_dirs[0][k]) > 0.3]
        reason = "rank-deficient Jacobian: only a combination with " + (", ".join(partners) or "other parameters") + " is determined"
    elif not curvature > 0:
        reason = "the cost does not rise around the estimate (flat or rough within +-20% of the start value)"
    elif abs(vertex) > PROFILE_SPAN:
        reason = f"the cost keeps falling beyond +-20% of the start value along it (rough cost; the search stopped at {v:.4g})"
    elif 1.96 * sd > abs(v):
        reason = f"95% interval wider than the estimate itself (+-{1.96 * sd:.3g})"
    return reason


def resolution(solver: str, scale: np.ndarray) -> np.ndarray:
    """The half-width below which a solver cannot place an estimate, per parameter in its own unit (``scale``:
    the start values): the pattern search's finest step (:data:`PATTERN_STEP_MIN`, 1% of the start value);
    least_squares' :data:`LS_RESOLUTION` (0.1%). No interval is narrower."""
    return (PATTERN_STEP_MIN if solver == "pattern" else LS_RESOLUTION) * scale


def assess(problem: LogResiduals, names, x, x0, scale, bounds, r: np.ndarray, J: np.ndarray, floor: np.ndarray, structural: dict[str, str]):
    """Estimates, 95% intervals, standard deviations and identifiability of each parameter at the fit ``x``;
    also the parameters at a bound and the Jacobian's singular values. ``bounds``: (lo, hi, lb, ub), in
    the parameters' units then relative to the start. ``floor``: the solver's resolution (no half-width is
    narrower). ``structural``: reasons the logs themselves give why a parameter cannot be determined."""
    lo, hi, lb, ub = bounds
    n = len(names)
    # identifiability from the Jacobian: zero columns and near-null directions
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    rank_tol = S.max() * max(J.shape) * 1e-10 if S.size and S.max() > 0 else 0.0
    col = np.linalg.norm(J, axis=0)
    null_dirs = Vt[S <= max(rank_tol, S.max() * 1e-6 if S.size else 0.0)]
    # intervals from the cost's profile along each parameter (one batch): a parabola through the
    # cost at -20%..+20% of the start value; its curvature gives the variance (Laplace), with the
    # noise level from the residual and the number of independent samples from its autocorrelation
    m_eff = np.count_nonzero(r) / max(_autocorrelation_factor(problem, r), 1.0)
    c_min = robust_cost(r)
    s2 = c_min / max(m_eff - n, 1.0)
    profile = _profiles(problem, x, lb, ub, c_min)
    est, ci, std, ident, notes = {}, {}, {}, {}, {}
    at_bound = []
    zero = col <= 1e-9 * max(col.max(), 1e-300)
    for i, name in enumerate(names):
        v = float((x0[i] if zero[i] else x[i]) * scale[i])  # nothing informs it: it keeps its start value
        est[name] = v
        curvature, vertex = profile[i]
        sd = float(math.sqrt(2.0 * s2 / curvature) * scale[i]) if curvature > 0 else float("inf")
        half = max(1.96 * sd, float(floor[i]))
        reason = structural.get(name) or _unidentifiable_reason(i, names, zero, null_dirs, curvature, vertex, v, sd)
        ident[name] = not reason
        notes[name] = reason
        if not reason:
            ci[name] = [v - half, v + half]
        elif math.isfinite(sd) and not (zero[i] or name in structural or reason.startswith("rank")):
            ci[name] = [float(max(lo[i], v - half)), float(min(hi[i], v + half))]
        else:  # the logs do not bound it: the whole admissible range
            ci[name] = [float(lo[i]), float(hi[i])]
        std[name] = sd if math.isfinite(sd) else None
        if x[i] <= lb[i] + 1e-6 * (ub[i] - lb[i]) or x[i] >= ub[i] - 1e-6 * (ub[i] - lb[i]):
            at_bound.append(name)
    return est, ci, std, ident, notes, at_bound, S


def structural_reasons(logs: list[LabLog], names, quality: SignalQuality, base: Params) -> dict[str, str]:
    """Parameters the logs cannot determine, by what the logs contain (not by the fit): static friction
    without a break-away segment in quantised or noisy logs (:mod:`plir_twin.identify.evidence`)."""
    out = {}
    for name in names:
        joint, _, key = name.partition(".")
        if key == "static_friction":
            reason = static_friction_reason(logs, joint, quality, base)
            if reason:
                out[name] = reason
    return out
