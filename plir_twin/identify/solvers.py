"""The identification's one optimiser entry, :func:`minimise`, and its solver backends.

Backends: :class:`LeastSquares` (scipy's trust-region reflective ``least_squares`` with bounds, either with scipy's
own 2-point Jacobian or with :func:`plir_twin.identify.core.forward_difference` repeated over finer steps) and
:class:`PatternSearch` (a batched compass search that judges each parameter by its own group's cost). Both
minimise a :class:`~plir_twin.identify.core.Residuals` definition over a box ``lb <= x <= ub``.
docs/identification.md says which one each fit uses and what was measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from plir_twin.identify.core import GroupedResiduals, Residuals, forward_difference
from plir_twin.progress import NULL, Progress

#: How a message names scipy's loss.
LOSS_LABELS = {"soft_l1": "soft-L1", "linear": "linear", "huber": "Huber", "cauchy": "Cauchy", "arctan": "arctan"}


@dataclass(frozen=True)
class Solution:
    """A backend's result: the estimate ``x`` (n,), a one-line ``message`` and scipy's ``status`` (None for the others)."""

    x: np.ndarray
    message: str
    status: int | None = None


@dataclass(frozen=True)
class LeastSquares:
    """scipy's ``least_squares(method="trf")`` with the bounds.

    ``fd_steps`` empty: scipy's own 2-point Jacobian with ``diff_step`` (relative to max(1, |x|)) and at most ``max_nfev``
    evaluations, scipy's result returned (calibrate). ``fd_steps`` given: the Jacobian from
    :func:`~plir_twin.identify.core.forward_difference` (one batch), one run per step, each from the best point so far,
    at most ``max_jacobians`` Jacobians in all; the best point evaluated (by ``cost`` of its residual) is the result (fit).
    Options left at None are not passed to scipy (its defaults)."""

    loss: str = "linear"
    f_scale: float = 1.0
    xtol: float = 1e-8
    ftol: float = 1e-8
    gtol: float = 1e-12
    diff_step: float | None = None
    x_scale: float | None = None
    max_nfev: int | None = None
    fd_steps: tuple[float, ...] = ()
    max_jacobians: int = 0
    cost: Callable[[np.ndarray], float] | None = None

    def scipy_options(self) -> dict:
        out = dict(bounds=None, method="trf")
        if self.loss != "linear":
            out.update(loss=self.loss, f_scale=self.f_scale)
        out.update(xtol=self.xtol, ftol=self.ftol, gtol=self.gtol)
        for key in ("diff_step", "x_scale", "max_nfev"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class PatternSearch:
    """A batched compass search from ``step0`` down to ``step_min`` (in the fit's coordinates), at most ``max_iterations``."""

    max_iterations: int
    step0: float = 0.2
    step_min: float = 0.01


def minimise(residuals: Residuals, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray, backend: LeastSquares | PatternSearch,
             progress: Progress = NULL) -> Solution:
    """The one optimiser entry: minimise ``residuals`` from ``x0`` within ``[lb, ub]`` with ``backend``; ``progress``
    counts the pattern search's iterations or least squares' Jacobians (with the cost)."""
    if isinstance(backend, PatternSearch):
        return _pattern_search(residuals, x0, lb, ub, backend, progress)
    if backend.fd_steps:
        return _staged_least_squares(residuals, x0, lb, ub, backend, progress)
    from scipy.optimize import least_squares

    opts = backend.scipy_options()
    opts["bounds"] = (lb, ub)
    sol = least_squares(lambda x: residuals.residuals_many([x])[0], x0, **opts)
    return Solution(sol.x, str(sol.message), int(sol.status))


class _Budget(Exception):
    """The Jacobian budget of a staged least_squares fit is spent."""


def _staged_least_squares(residuals: Residuals, x0, lb, ub, ls: LeastSquares, progress: Progress) -> Solution:
    """:class:`LeastSquares` with the core's Jacobian, repeated with finer difference steps (``ls.fd_steps``): where the
    residual is rough at the scale of the step (stick-slip and gap impacts shift by whole frames) the trust region
    collapses once the remaining error is about that scale, and the next run starts from the best point."""
    from scipy.optimize import least_squares

    best = {"x": x0, "cost": ls.cost(residuals.residuals_many([x0])[0]), "jacobians": 0, "evaluations": 0}

    def fun(x):
        r = residuals.residuals_many([x])[0]
        c = ls.cost(r)
        best["evaluations"] += 1
        if c < best["cost"]:
            best.update(x=np.clip(x, lb, ub), cost=c)
        return r

    def jac(x, h):
        if best["jacobians"] >= ls.max_jacobians:
            raise _Budget
        best["jacobians"] += 1
        progress.update(cost=best["cost"])
        return forward_difference(residuals, x, np.full(len(x), h), ub)

    opts = ls.scipy_options()
    opts["bounds"] = (lb, ub)
    stages = []
    for h in ls.fd_steps:
        before = (best["jacobians"], best["evaluations"])
        try:
            res = least_squares(fun, best["x"], jac=lambda y, h=h: jac(y, h), **opts)
            why = {1: "gradient", 2: "cost change", 3: "step", 4: "cost change and step"}.get(res.status, res.message)
        except _Budget:
            why = "iteration limit"
        stages.append(f"step {h:g}: {best['jacobians'] - before[0]} Jacobians, {best['evaluations'] - before[1]} evaluations, "
                      f"cost {best['cost']:.6g} ({why})")
        if best["jacobians"] >= ls.max_jacobians:
            break
    spent = best["jacobians"] >= ls.max_jacobians
    done = f"stopped after {ls.max_jacobians} iterations" if spent else f"converged after {best['jacobians']} iterations"
    label = LOSS_LABELS.get(ls.loss, ls.loss)
    return Solution(best["x"], f"least_squares (trf, {label}) {done}; difference " + "; ".join(stages))


def _pattern_search(problem: GroupedResiduals, x0, lb, ub, ps: PatternSearch, progress: Progress) -> Solution:
    """Batched compass search: every iteration steps all 2n neighbours x +- step_i e_i in ONE call of
    ``residuals_many``. A move of parameter i is judged by the cost of its group (``problem.groups[i]``; None: the
    total); all improving moves together are taken when that lowers the total cost, else the single most improving
    one; a parameter whose step finds nothing halves its step, down to ``ps.step_min``. Robust where the residual is
    piecewise smooth at the scale of the steps, where finite-difference Gauss-Newton steps stall."""
    n = len(x0)
    groups = problem.groups

    def own(i, total, per_group):
        return total if groups[i] is None else per_group[groups[i]]

    x = x0.copy()
    total, per_joint = problem.costs(problem.residuals_many([x])[0])
    step = np.full(n, ps.step0)
    for it in range(ps.max_iterations):
        progress.update(cost=total)
        pts, moves = _neighbours(x, step, lb, ub)
        if not pts:
            break
        evals = [problem.costs(r) for r in problem.residuals_many(pts)]
        improving = {}  # i -> (move, relative improvement of its own cost)
        for (i, d), (t, pj) in zip(moves, evals):
            base = own(i, total, per_joint)
            c = own(i, t, pj)
            gain = (base - c) / base if base > 0 else 0.0
            if c < base and (i not in improving or gain > improving[i][1]):
                improving[i] = (d, gain)
        for i in range(n):
            if i not in improving:
                step[i] = max(step[i] / 2.0, ps.step_min)
        if not improving:
            if np.all(step <= ps.step_min * (1 + 1e-9)):
                return Solution(x, f"converged: no move of {ps.step_min:.0%} of a start value lowers the cost (after {it + 1} iterations)")
            continue
        combo = x.copy()
        for i, (d, _) in improving.items():
            combo[i] = np.clip(x[i] + d, lb[i], ub[i])
        t, pj = problem.costs(problem.residuals_many([combo])[0]) if len(improving) > 1 else (math.inf, None)
        if t < total:
            x, total, per_joint = combo, t, pj
        else:
            i = max(improving, key=lambda k: improving[k][1])
            k = next(m for m, (ii, d) in enumerate(moves) if ii == i and d == improving[i][0])
            x, (total, per_joint) = pts[k], evals[k]
    return Solution(x, f"stopped after {ps.max_iterations} iterations (largest step {step.max():.3g} of the start values)")


def _neighbours(x, step, lb, ub):
    """The compass points x +- step_i e_i clipped into the box (those that move), and their (i, move)."""
    pts, moves = [], []
    for i in range(len(x)):
        for sgn in (1.0, -1.0):
            y = x.copy()
            y[i] = np.clip(x[i] + sgn * step[i], lb[i], ub[i])
            if y[i] != x[i]:
                pts.append(y)
                moves.append((i, y[i] - x[i]))
    return pts, moves
