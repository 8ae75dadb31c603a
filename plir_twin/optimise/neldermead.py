"""Nelder-Mead with bounds (Sections 4.1.3, 4.2.3): scipy.optimize's ``_minimize_neldermead`` ported, so that the
objective can be told the threshold a trial point must beat.

Steps, bounds clipping, initial simplex, stopping rules (``xatol``, ``fatol``, ``maxfev``, ``maxiter``) and the order
of the calls are scipy 1.17's (BSD-3-Clause, the SciPy Developers; scipy/optimize/_optimize.py): with ``bounded=None``
:func:`minimize` gives scipy's calls, iterates and result bit for bit (tests/test_neldermead.py).

**Thresholds.** Nelder-Mead keeps a trial point only if its value is below one it holds: the reflection the worst
vertex's, the expansion the reflection's, the outside contraction the reflection's (``<=``), the inside contraction
the worst vertex's. ``bounded(x, limit, strict)`` is called for these points: it may return a lower bound of the
value that is ``>= limit`` (``> limit`` with ``strict``), which rejects the point whatever the exact value. Every
branch goes as with the exact value and a rejected point is never a vertex, so iterates and result are ``fun``'s.
Initial and shrink vertices are evaluated with ``fun``. The robust ITO stops rolling out twins this way
(:meth:`plir_twin.optimise.robust.RobustEvaluator.evaluate_bounded`; docs/manoeuvre-library.md).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import OptimizeResult

#: scipy's coefficients (non-adaptive): reflection rho, expansion chi, contraction psi, shrink sigma.
RHO, CHI, PSI, SIGMA = 1.0, 2.0, 0.5, 0.5
#: scipy's initial simplex without ``initial_simplex``: 5% of each non-zero coordinate, else 0.00025.
NONZDELT, ZDELT = 0.05, 0.00025
#: scipy's messages (scipy.optimize._optimize._status_message).
MESSAGES = {"success": "Optimization terminated successfully.", "maxfev": "Maximum number of function evaluations has been exceeded.",
            "maxiter": "Maximum number of iterations has been exceeded."}


class _Budget(Exception):
    """scipy's _MaxFuncCallError: a call past ``maxfev``."""


class _Counted:
    """scipy's ``_wrap_scalar_function_maxfun_validation``: counts the calls, refuses one past ``maxfun``, hands the
    function a copy of ``x`` and a float back."""

    def __init__(self, fun: Callable, bounded: Callable | None, maxfun: float):
        self.fun, self.bounded, self.maxfun, self.calls = fun, bounded, maxfun, 0

    def __call__(self, x, limit: float | None = None, strict: bool = False) -> float:
        if self.calls >= self.maxfun:
            raise _Budget
        self.calls += 1
        if limit is None or self.bounded is None or not np.isfinite(limit):
            fx = self.fun(np.copy(x))
        else:
            fx = self.bounded(np.copy(x), float(limit), strict)
        return fx if np.isscalar(fx) else np.asarray(fx).item()


def _limits(n: int, maxiter, maxfev) -> tuple[float, float]:
    """scipy's defaults: both 200 n where neither is given; the missing one unbounded (or 200 n next to an unbounded one)."""
    if maxiter is None and maxfev is None:
        return n * 200, n * 200
    if maxiter is None:
        return (n * 200 if maxfev == np.inf else np.inf), maxfev
    if maxfev is None:
        return maxiter, (n * 200 if maxiter == np.inf else np.inf)
    return maxiter, maxfev


def _simplex(x0: np.ndarray, initial_simplex, lb, ub) -> np.ndarray:
    """The (N + 1, N) initial simplex: ``initial_simplex`` or scipy's from ``x0``; with bounds, vertices above an upper
    bound reflected into the box, then every vertex clipped into it."""
    if initial_simplex is None:
        sim = np.empty((len(x0) + 1, len(x0)), dtype=x0.dtype)
        sim[0] = x0
        for k in range(len(x0)):
            y = np.array(x0, copy=True)
            y[k] = (1 + NONZDELT) * y[k] if y[k] != 0 else ZDELT
            sim[k + 1] = y
    else:
        sim = np.atleast_2d(initial_simplex).copy()
        sim = np.asarray(sim, dtype=sim.dtype if np.issubdtype(sim.dtype, np.inexact) else np.float64)
        if sim.ndim != 2 or sim.shape[0] != sim.shape[1] + 1:
            raise ValueError("`initial_simplex` should be an array of shape (N+1,N)")
        if len(x0) != sim.shape[1]:
            raise ValueError("Size of `initial_simplex` is not consistent with `x0`")
    if lb is not None:
        sim = np.clip(np.where(sim > ub, 2 * ub - sim, sim), lb, ub)
    return sim


def _sort(sim: np.ndarray, fsim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ind = np.argsort(fsim)
    return np.take(sim, ind, 0), np.take(fsim, ind, 0)


def _step(f: _Counted, sim: np.ndarray, fsim: np.ndarray, clip: Callable) -> None:
    """One Nelder-Mead iteration on the sorted simplex, in place (scipy's loop body): reflect; expand, keep, contract
    outside or inside; shrink where the contraction fails. Trial points get their acceptance threshold."""
    n = sim.shape[1]
    xbar = np.add.reduce(sim[:-1], 0) / n
    xr = clip((1 + RHO) * xbar - RHO * sim[-1])
    fxr = f(xr, fsim[-1])  # at or above the worst vertex: an inside contraction follows, whatever its exact value
    if fxr < fsim[0]:
        xe = clip((1 + RHO * CHI) * xbar - RHO * CHI * sim[-1])
        fxe = f(xe, fxr)
        sim[-1], fsim[-1] = (xe, fxe) if fxe < fxr else (xr, fxr)
        return
    if fxr < fsim[-2]:
        sim[-1], fsim[-1] = xr, fxr
        return
    if fxr < fsim[-1]:
        xc = clip((1 + PSI * RHO) * xbar - PSI * RHO * sim[-1])
        fxc = f(xc, fxr, True)  # kept where fxc <= fxr: only a value above fxr rejects it
        if fxc <= fxr:
            sim[-1], fsim[-1] = xc, fxc
            return
    else:
        xcc = clip((1 - PSI) * xbar + PSI * sim[-1])
        fxcc = f(xcc, fsim[-1])
        if fxcc < fsim[-1]:
            sim[-1], fsim[-1] = xcc, fxcc
            return
    for j in range(1, n + 1):
        sim[j] = clip(sim[0] + SIGMA * (sim[j] - sim[0]))
        fsim[j] = f(sim[j])


def minimize(fun: Callable, x0, *, bounds=None, initial_simplex=None, xatol: float = 1e-4, fatol: float = 1e-4, maxiter=None,
             maxfev=None, bounded: Callable | None = None) -> OptimizeResult:
    """Minimise ``fun(x) -> float`` from ``x0`` (N,) as ``scipy.optimize.minimize(fun, x0, method="Nelder-Mead",
    bounds=bounds, options={"initial_simplex", "xatol", "fatol", "maxiter", "maxfev"})`` does; ``bounds``: a sequence
    of N (lo, hi) pairs or None. ``bounded(x, limit, strict) -> float``: the value of a trial point or a lower bound
    of it at or above ``limit`` (above it with ``strict``), module docstring. Returns scipy's OptimizeResult: ``x``,
    ``fun``, ``nit``, ``nfev``, ``status`` (0 converged, 1 maxfev, 2 maxiter), ``success``, ``message``,
    ``final_simplex``."""
    x0 = np.atleast_1d(np.asarray(x0)).flatten()
    x0 = np.asarray(x0, dtype=x0.dtype if np.issubdtype(x0.dtype, np.inexact) else np.float64)
    lb = ub = None
    if bounds is not None:
        lb, ub = (np.array([float(-np.inf if b[i] is None else b[i]) for b in bounds]) for i in (0, 1))
        if (lb > ub).any():
            raise ValueError("Nelder Mead - one of the lower bounds is greater than an upper bound.")
        x0 = np.clip(x0, lb, ub)
    sim = _simplex(x0, initial_simplex, lb, ub)
    n = sim.shape[1]
    maxiter, maxfun = _limits(n, maxiter, maxfev)
    clip = (lambda x: np.clip(x, lb, ub)) if lb is not None else (lambda x: x)
    f = _Counted(fun, bounded, maxfun)
    fsim = np.full((n + 1,), np.inf, dtype=float)
    try:
        for k in range(n + 1):
            fsim[k] = f(sim[k])
    except _Budget:
        pass
    sim, fsim = _sort(*_sort(sim, fsim))
    iterations = 1
    while f.calls < maxfun and iterations < maxiter:
        try:
            if np.max(np.ravel(np.abs(sim[1:] - sim[0]))) <= xatol and np.max(np.abs(fsim[0] - fsim[1:])) <= fatol:
                break
            _step(f, sim, fsim, clip)
            iterations += 1
        except _Budget:
            pass
        sim, fsim = _sort(sim, fsim)
    status = 1 if f.calls >= maxfun else 2 if iterations >= maxiter else 0
    return OptimizeResult(fun=np.min(fsim), nit=iterations, nfev=f.calls, status=status, success=status == 0,
                          message=MESSAGES[("success", "maxfev", "maxiter")[status]], x=sim[0], final_simplex=(sim, fsim))
