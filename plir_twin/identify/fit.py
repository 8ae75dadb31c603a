"""Parameter identification from lab logs: robust least squares on closed-loop rollouts of the logged commands.

Any subset of the twin's parameters (overlay names: ``rear_arm.static_friction``, ``mass.core``) is fitted to one
or more lab logs at once (Sections 5.3.2, 6.1). The residuals are :class:`~plir_twin.identify.log_residuals.LogResiduals`,
the optimiser :func:`plir_twin.identify.solvers.minimise` (the pattern search by default, or least squares), the
intervals and identifiability :mod:`plir_twin.identify.uncertainty`; the measured comparison of the solvers and the
method are in docs/identification.md.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from plir_twin.exceptions import IdentificationError, ParameterError
from plir_twin.identify.core import forward_difference
from plir_twin.identify.evidence import sensor_warning, signal_quality
from plir_twin.identify.log_residuals import (  # noqa: F401  (public names of this module before the split)
    F_SCALE,
    MOVING_SPEED,
    MOVING_TAIL_S,
    LogResiduals,
    logged_spikes,
    reference_from_log,
    robust_cost,
)
from plir_twin.identify.results import IdentificationResult, fit_figure, report_markdown  # noqa: F401
from plir_twin.identify.solvers import LeastSquares, PatternSearch, minimise
from plir_twin.identify.uncertainty import (  # noqa: F401
    DEFAULT_SOLVER,
    LS_RESOLUTION,
    LS_XTOL,
    PATTERN_STEP_MIN,
    SOLVERS,
    assess,
    resolution,
    structural_reasons,
)
from plir_twin.model.actuator import FITTABLE
from plir_twin.params import ACTUATORS, Params, spec
from plir_twin.progress import Progress, task
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import ClosedLoopEvaluator
from plir_twin.sim.logs import LabLog

_Problem = LogResiduals  # the residual definition's name before the split

# Parameters a log can inform: the actuators' physics and the robot's geometry and masses.
ACTUATOR_FITTABLE = FITTABLE  # the actuator's own list (plir_twin.model.actuator)
SECTION_FITTABLE = ("geometry.", "mass.", "line.")
FD_STEP = 0.05  # forward-difference step, relative to the parameter's scale (stick-slip makes the residual rough below that)
LS_FTOL = 1e-8  # least_squares' relative cost tolerance
LS_FD_STEPS = (0.05, 0.01, 0.002)  # the Jacobian's forward-difference steps, one least_squares run each


def check_names(names) -> tuple[str, ...]:
    """Validate the names to fit: known, fittable, no repeats."""
    out = []
    for name in names:
        name = name.strip()
        if not name:
            continue
        spec(name)  # raises ParameterError naming it when unknown
        section, _, key = name.partition(".")
        ok = (section in ACTUATORS and key in ACTUATOR_FITTABLE) or any(name.startswith(s) for s in SECTION_FITTABLE)
        if not ok or spec(name).integer:
            raise ParameterError(
                f"parameter '{name}' cannot be identified from logs (fittable: ACTUATOR.{{{','.join(ACTUATOR_FITTABLE)}}}, "
                f"geometry.*, mass.*, line.*)"
            )
        if name in out:
            raise ParameterError(f"parameter '{name}' is given twice")
        out.append(name)
    if not out:
        raise ParameterError("no parameter to identify (give --fit NAME[,NAME...])")
    return tuple(out)


def default_bounds(name: str, start: float) -> tuple[float, float]:
    """Admissible range when none is given: [start/10, 10 start] within the parameter's own limits
    (from 0 for parameters that may vanish, such as friction)."""
    s = spec(name)
    scale = abs(start) if start != 0 else max(abs(s.default), 1e-6)
    lo = 0.0 if (s.minimum is not None and s.minimum == 0.0) else scale / 10.0
    if s.minimum is not None:
        lo = max(lo, s.minimum)
    hi = 10.0 * scale
    if s.maximum is not None:
        hi = min(hi, s.maximum)
    return lo, hi


def _start_and_bounds(names, base: Params, start, bounds) -> tuple[np.ndarray, list[float], list[float]]:
    """Start values and (low, high) bounds of ``names``, checked against each other and the schema."""
    start = dict(start or {})
    for n in start:
        if n not in names:
            raise ParameterError(f"start value for '{n}', which is not among the parameters to identify")
    v0 = np.array([float(start.get(n, base[n])) for n in names])
    lo, hi = [], []
    for n, v in zip(names, v0):
        b = (bounds or {}).get(n) or default_bounds(n, v)
        b_lo, b_hi = float(b[0]), float(b[1])
        if not b_lo < b_hi:
            raise ParameterError(f"bounds of '{n}': low {b_lo:g} must be below high {b_hi:g}")
        if not b_lo <= v <= b_hi:
            raise ParameterError(f"bounds of '{n}' [{b_lo:g}, {b_hi:g}] exclude its start value {v:g}")
        s = spec(n)
        if s.minimum is not None and b_lo < s.minimum or s.positive and b_lo <= 0:
            raise ParameterError(f"bounds of '{n}': low {b_lo:g} is outside the parameter's admissible range (>= {s.minimum:g})")
        if s.maximum is not None and b_hi > s.maximum:
            raise ParameterError(f"bounds of '{n}': high {b_hi:g} is outside the parameter's admissible range (<= {s.maximum:g})")
        lo.append(b_lo)
        hi.append(b_hi)
    for n in (bounds or {}):
        if n not in names:
            raise ParameterError(f"bounds for '{n}', which is not among the parameters to identify")
    return v0, lo, hi


def identify(
    logs: list[LabLog],
    names,
    base: Params | None = None,
    start: dict[str, float] | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    sensors: str = "ideal",
    current_cutoff_hz: float | None = 2.0,
    seeds: int = 1,
    integrator_off_at_setpoint: bool = False,
    moving_only: bool = True,
    max_iterations: int = 30,
    nthread: int | None = None,
    log_names: list[str] | None = None,
    replay_spikes_A: float | None = None,
    progress: Progress | None = None,
    solver: str = DEFAULT_SOLVER,
) -> IdentificationResult:
    """Fit ``names`` to ``logs`` (docs/identification.md).

    ``base``: the parameters everything else keeps (default: the twin's defaults). ``start``: start values (default:
    ``base``'s). ``bounds``: ``{name: (low, high)}``; the start must lie inside. ``sensors``: ``"ideal"`` or ``"lab"``
    (the ADCs' quantisation and noise in the loop, averaged over ``seeds`` noise draws). ``current_cutoff_hz``: low-pass
    of the currents before they are compared (None: raw). ``integrator_off_at_setpoint``: the controller option the log
    was recorded with. ``solver``: ``"least_squares"`` (scipy's trf) or ``"pattern"`` (the batched compass search).
    ``max_iterations``: least_squares' Jacobians (one batch of n x logs rollouts each) or pattern-search steps (one batch
    of 2 n x logs each). ``replay_spikes_A``: put the logs' one-frame current spikes larger than this back into the
    simulated loop (:func:`logged_spikes`: dropped packets); None: off (the Table A.3/A.4 loops' own potentiometer
    spikes are 3-5 A). ``progress`` (:mod:`plir_twin.progress`): counts the iterations, with the cost.
    """
    t0 = time.perf_counter()
    names = check_names(names)
    base = base if base is not None else Params()
    if sensors not in ("lab", "ideal"):
        raise IdentificationError(f"sensors must be 'lab' or 'ideal', got {sensors!r}")
    if solver not in SOLVERS:
        raise IdentificationError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    v0, lo, hi = _start_and_bounds(names, base, start, bounds)
    scale = np.array([abs(v) if v != 0 else max(abs(h), 1e-9) for v, h in zip(v0, hi)])
    problem = LogResiduals(list(logs), names, base, scale, sensors, nthread, current_cutoff_hz, seeds, integrator_off_at_setpoint,
                           moving_only, replay_spikes_A)
    x0 = v0 / scale
    lb, ub = np.array(lo) / scale, np.array(hi) / scale
    # keep the start strictly inside (scipy's trust region needs it)
    x0 = np.clip(x0, lb + 1e-9 * (ub - lb), ub - 1e-9 * (ub - lb))
    r0 = problem.residuals_many([x0])[0]
    if not np.all(np.isfinite(r0)):
        raise IdentificationError("the closed loop goes unstable with the start values on these logs: give other --start values")
    with task(progress, max_iterations, "fit iterations") as bar:
        sol = minimise(problem, x0, lb, ub, backend(solver, max_iterations), progress=bar)
    message = sol.message + (f"; {problem.spikes_replayed} logged current spikes replayed" if replay_spikes_A else "")
    return _result(problem, sol.x, x0, v0, (lo, hi, lb, ub), r0, solver, sensors, message,
                   list(log_names or [log.source for log in logs]), t0)


def backend(solver: str, max_iterations: int) -> LeastSquares | PatternSearch:
    """The solver backend of ``solver`` ("least_squares" or "pattern") with the fit's settings (docs/identification.md)."""
    if solver == "pattern":
        return PatternSearch(max_iterations, step0=0.2, step_min=PATTERN_STEP_MIN)
    return LeastSquares(loss="soft_l1", f_scale=F_SCALE, xtol=LS_XTOL, ftol=LS_FTOL, gtol=1e-12, fd_steps=LS_FD_STEPS,
                        max_jacobians=max_iterations, cost=robust_cost)


def _result(problem: LogResiduals, x, x0, v0, bounds, r0, solver: str, sensors: str, message: str, log_names, t0: float) -> IdentificationResult:
    """The fit's result at ``x``: the Jacobian (one batch), intervals and identifiability, residuals and counts."""
    lo, hi, lb, ub = bounds
    names, base, scale = problem.names, problem.base, problem.scale
    r = problem.residuals_many([x])[0]
    J = forward_difference(problem, x, np.full(len(x), FD_STEP), ub)
    floor = resolution(solver, scale)
    quality = signal_quality(problem.logs)
    est, ci, std, ident, notes, at_bound, S = assess(problem, names, x, x0, scale, bounds, r, J, floor,
                                                     structural_reasons(problem.logs, names, quality, base))
    warning = sensor_warning(quality, sensors, base)
    return IdentificationResult(
        names=names, start={n: float(v) for n, v in zip(names, v0)}, estimates=est, ci95=ci, std=std,
        bounds={n: [lo[i], hi[i]] for i, n in enumerate(names)}, identifiable=ident, notes=notes,
        residual_rms=problem.rms_by_signal(r), residual_rms_start=problem.rms_by_signal(r0),
        cost_start=robust_cost(r0), cost=robust_cost(r), rollouts=problem.rollouts, batches=problem.batches,
        wall_s=time.perf_counter() - t0, sensors=sensors, message=message, logs=log_names, singular_values=[float(s) for s in S],
        at_bound=at_bound, base_changed=dict(base.changed()), solver=solver,
        resolution={n: float(f) for n, f in zip(names, floor)}, warnings=[warning] if warning else [],
        base_sources={n: base.sources.get(n, "") for n in base.changed()},
    )


def _fit_task(logs, names, base_values, start, bounds, kwargs, base_sources=None):
    """One start of a multi-start fit (module level: it runs in worker processes or on Dask)."""
    return identify(logs, names, base=Params(base_values, base_sources), start=start, bounds=bounds, **kwargs)


def start_points(names, first: dict[str, float], bounds: dict[str, tuple[float, float]], n: int, seed: int) -> list[dict[str, float]]:
    """``n`` start points: the given one, then draws log-uniform in [start/2, 2 start] within the bounds."""
    rng = np.random.default_rng(seed)
    out = [dict(first)]
    for _ in range(n - 1):
        pt = {}
        for name in names:
            v = first[name]
            lo, hi = bounds[name]
            if v > 0:
                w = float(np.exp(rng.uniform(math.log(v / 2), math.log(v * 2))))
            else:
                w = float(rng.uniform(lo, hi))
            pt[name] = float(min(max(w, lo + 1e-6 * (hi - lo)), hi - 1e-6 * (hi - lo)))
        out.append(pt)
    return out


def identify_multistart(
    logs: list[LabLog], names, starts: int = 4, seed: int = 0, workers: int | None = None, scheduler: str | None = None,
    base: Params | None = None, start: dict[str, float] | None = None, bounds: dict[str, tuple[float, float]] | None = None,
    progress: Progress | None = None, **kwargs,
) -> tuple[IdentificationResult, list[IdentificationResult]]:
    """Several fits from different starts through the sweep executor (local workers or Dask); the best
    (lowest cost) first, then all of them in start order. Rollouts and wall time of the best include all.
    ``progress`` (:mod:`plir_twin.progress`): each fit's iterations where the fits run here one after
    another, else the fits finished."""
    from plir_twin import budget
    from plir_twin.optimise.sweep import map_tasks

    t0 = time.perf_counter()
    budget.check_count("starts", starts, f"--starts {starts}")  # before any fit
    names = check_names(names)
    base = base if base is not None else Params()
    for what, given in (("start value", start), ("bounds", bounds)):
        for n in given or {}:
            if n not in names:
                raise ParameterError(f"{what} for '{n}', which is not among the parameters to identify")
    first = {n: float((start or {}).get(n, base[n])) for n in names}
    full_bounds = {n: tuple((bounds or {}).get(n) or default_bounds(n, first[n])) for n in names}
    points = start_points(names, first, full_bounds, max(int(starts), 1), seed)
    several = (scheduler is not None or (workers or 1) > 1) and len(points) > 1
    kw = dict(kwargs)
    if several:
        kw.setdefault("nthread", 1)  # one core per fit when the fits run side by side
    here = not several and scheduler is None  # the fits run in this process: each one reports its iterations
    if here:
        kw["progress"] = progress
    sources = {n: base.sources[n] for n in base.changed() if n in base.sources}
    args = [(list(logs), names, dict(base.changed()), pt, full_bounds, kw, sources) for pt in points]
    results: list[IdentificationResult | None] = [None] * len(points)
    with task(None if here else progress, len(points), "fits") as bar:
        for i, res in map_tasks(_fit_task, args, workers=workers if several else 1, scheduler=scheduler, what="no fit was finished"):
            results[i] = res
            bar.update(best_cost=min(r.cost for r in results if r is not None))
    done = [r for r in results if r is not None]
    best = min(done, key=lambda r: r.cost)
    best = dataclasses.replace(best, rollouts=sum(r.rollouts for r in done), batches=sum(r.batches for r in done),
                               wall_s=time.perf_counter() - t0)
    return best, done


def simulated_signals(logs: list[LabLog], params: Params, sensors: str = "ideal", integrator_off_at_setpoint: bool = False,
                      replay_spikes_A: float | None = None) -> list[dict]:
    """The twin's signals for each log's commands with ``params`` (for plots of the fit)."""
    refs = [reference_from_log(log) for log in logs]
    opts = [Options(ideal_sensors=sensors == "ideal", pre_hold_s=0.0, post_hold_s=0.0, integrator_off_at_setpoint=integrator_off_at_setpoint,
                    command_override=logged_spikes(log, replay_spikes_A) if replay_spikes_A else None) for log in logs]
    return ClosedLoopEvaluator(params).measure(refs, options_list=opts)
