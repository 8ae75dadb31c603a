"""Trajectory optimisation (Chapter 4): TRO and ITO with Nelder-Mead, on the ID or the closed-loop model.

TRO (Section 4.1): the first n - 1 unscaled interval ratios r' (the last is kappa minus their sum, eq. 4.2), each
evaluation time-scaled to the limits (Section 2.3.4), cost J (eq. 2.33, C). ITO (Section 4.2): the interval times r
(s) themselves, cost J^P (eq. 4.3); on the closed loop with the "settled" objective, the settled charge in J's place
(:func:`plir_twin.sim.evaluator.cost`, read from the evaluator by :func:`~plir_twin.sim.evaluator.cost_on`). scipy's
Nelder-Mead with bounds (ported, :mod:`plir_twin.optimise.neldermead`: it can stop a robust evaluation early) and the
initial simplex of Sections 4.1.3/4.2.3, on any :class:`~plir_twin.sim.evaluator.Evaluator`, with the guardrails of :mod:`plir_twin.optimise.guard`.
Guardrails, what ``evaluations`` and ``iterations`` count: docs/optimisation.md#tro-and-ito-optimiseintervalspy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from plir_twin import budget
from plir_twin.exceptions import ScenarioError
from plir_twin.optimise import neldermead
from plir_twin.optimise.guard import Constraint, Point, at_bounds, best_point, broken_limits, guard, pick_start
from plir_twin.params import Params
from plir_twin.progress import Progress, task
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import METHODS, WINDOW, Evaluator, cost_on, evaluator, objective_of, twin_of
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import settle_of
from plir_twin.sim.solver import command_at, id_model, solve, waypoint_angles
from plir_twin.trajectory.command import Command
from plir_twin.trajectory.spline import KAPPA_S

#: Section 4.1.3 (TRO, one variable r'_0): bounds [0.015, 0.085] s, initial step 0.07 s (the whole
#: domain). Its initial guess of 0.001 s lies outside its own bounds; see optimise() for the start used.
TRO_BOUNDS = (0.015, 0.085)
TRO_STEP = 0.07
#: Section 4.2.3 (ITO): bounds [0.3, 2] s, initial guess 0.4 s, initial step 1.6 s per variable.
ITO_BOUNDS = (0.3, 2.0)
ITO_GUESS = 0.4
ITO_STEP = 1.6


@dataclass
class Evaluation:
    x: list[float]  # the optimiser's variables
    interval_times_s: list[float]  # r (scaled for TRO)
    charge_C: float
    cost_C: float  # J (TRO) or J^P (ITO), or their settled forms (the evaluator's objective)
    violated: list[str]  # the limits broken
    duration_s: float
    clearance_m: dict = field(default_factory=dict)  # path -> distance from the boxes (None: no box)
    clearance_penalty_C: float = 0.0
    complete: bool = True  # False: stopped early, cost_C a lower bound that already rejected the point (Objective.bounded)


class ResultViews:
    """What every optimiser's result derives from its record and baseline (TRO/ITO here, spacetime too)."""

    @property
    def command(self) -> Command:
        """The optimal command (what every later stage plays: no re-solving)."""
        return self.record.command

    @property
    def baseline_charge_C(self) -> float:
        return self.baseline.charge_C

    @property
    def reduction(self) -> float:
        return 1.0 - self.record.charge_C / self.baseline.charge_C

    def objective_json(self) -> dict:
        """What was minimised (``objective``, :data:`plir_twin.sim.evaluator.OBJECTIVES`) and both charges of the result
        and its baseline: J (eq. 2.33) and, on the closed loop, the settled charge (C) and the lag at the window's end (m;
        sim/settle.py; None on the ID model, which has no lag)."""
        r, b = settle_of(self.record), settle_of(self.baseline)
        return {"objective": self.objective, "settled_charge_C": r.get("charge_C"), "lag_m": r.get("lag_m"),
                "baseline_settled_charge_C": b.get("charge_C"), "baseline_lag_m": b.get("lag_m"),
                "settled_reduction": 1.0 - r["charge_C"] / b["charge_C"] if r and b else None}


@dataclass
class OptimisationResult(ResultViews):
    method: str
    model: str
    record: TrajectoryRecord  # the best trajectory, on the chosen model
    x: list[float]
    cost_C: float
    evaluations: int
    iterations: int
    baseline: TrajectoryRecord  # equal intervals, time-scaled, on the chosen model
    trace: list[Evaluation] = field(default_factory=list)
    wall_s: float = 0.0
    success: bool = True
    message: str = ""  # the simplex's own message
    reason: str = ""  # why the result is not acceptable ("" when success)
    start: Point | None = None  # the start the simplex began from (feasible unless start_note says otherwise)
    start_note: str = ""
    given_start: list[float] | None = None  # the start asked for, where it was replaced
    best: Point | None = None
    clearance_required_m: float | None = None
    objective: str = WINDOW  # what was minimised (plir_twin.sim.evaluator.OBJECTIVES)

    def summary(self) -> dict:
        out = self.record.summary()
        out["optimiser"] = {
            "method": self.method,
            "model": self.model,
            **self.objective_json(),
            "x": self.x,
            "cost_C": self.cost_C,
            "evaluations": self.evaluations,
            "iterations": self.iterations,
            "baseline_charge_C": self.baseline_charge_C,
            "baseline_duration_s": self.baseline.duration_s,
            "baseline_interval_times_s": self.baseline.interval_times_s.tolist(),
            "charge_reduction": self.reduction,
            "success": self.success,
            "reason": self.reason,
            "message": self.message,
            "start_cost_C": self.start.cost_C if self.start is not None else None,
            "start": self._start_json(),
            "clearance_required_m": self.clearance_required_m,
            "wall_s": self.wall_s,
            "trace": [e.__dict__ for e in self.trace],
        }
        if self.best is not None:
            out["clearance"] = self.best.clearance_json()
        return out

    def _start_json(self) -> dict | None:
        if self.start is None:
            return None
        return {"x": list(self.start.x), "cost_C": self.start.cost_C, "feasible": self.start.feasible, "note": self.start_note,
                "replaced": self.given_start is not None, "given_x": self.given_start}


#: TRO: what a point whose last ratio kappa - sum(r') falls below the ratios' lower bound costs per second outside
#: (C/s: the torque penalty's 160 C per unit of scaling over the ratios' 0.1 s scale).
TRO_OUTSIDE_C_PER_S = 1600.0
#: TRO: what a point costs on top when no time scaling within the work limit meets the limits.
TRO_UNSCALABLE_C = 1000.0


def _rejects(value: float, limit: float, strict: bool) -> bool:
    """Whether a cost (or a lower bound of it) rejects a Nelder-Mead trial point against ``limit``: at or above it, or
    above it with ``strict`` (neldermead's thresholds)."""
    return value > limit if strict else value >= limit


def _may_beat(p: Point, best: Point) -> bool:
    """Whether a point stopped early (its cost a lower bound, its feasibility known only where it already fails) could
    be guard.best_point's choice over ``best``, the best complete point."""
    if best.feasible:
        return p.feasible and p.cost_C <= best.cost_C
    return p.feasible or p.cost_C <= best.cost_C


class Objective:
    """J or J^P of interval variables on one evaluator (or their settled forms: the evaluator's objective,
    :func:`~plir_twin.sim.evaluator.cost_on`), with every evaluation recorded (and cached)."""

    def __init__(self, scenario: Scenario, method: str, model: Evaluator, constraint: Constraint | None = None):
        if method not in METHODS:
            raise ScenarioError(f"method must be 'tro' or 'ito', got {method!r}")
        self.scenario, self.method, self.evaluator = scenario, method, model
        self.params = model.params
        self.twin = twin_of(model, scenario.gripper)
        self.q_wp = waypoint_angles(id_model(self.twin).kin, scenario.waypoints, scenario.source)
        self.n = len(self.q_wp) - 1
        self.constraint = constraint
        self.trace: list[Evaluation] = []
        self._cache: dict[tuple, Point] = {}
        self._partial: dict[tuple, object] = {}  # points whose evaluation stopped early: the evaluator's Partial
        self._trace_at: dict[tuple, int] = {}  # a point's entry in the trace
        self.min_ratio_s = 0.0  # TRO: the lower bound the last ratio kappa - sum(r') keeps (set with the domain)
        self.on_evaluation = lambda: None  # called after each new evaluation (a progress bar)

    def intervals(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        if self.method == "tro":
            return np.append(x, KAPPA_S - x.sum())  # eq. 4.2
        return x

    def command(self, x) -> Command:
        """TRO: the command time-scaled on the ID model from the ratios; ITO: the command at the times."""
        r = self.intervals(x)
        if self.method == "tro":
            if np.any(r <= 0):
                raise ScenarioError(f"unscaled ratios {r.tolist()} must be positive and sum to kappa = {KAPPA_S} s")
            return solve(self.scenario, self.twin, unscaled_intervals=r, waypoint_q=self.q_wp).command
        return command_at(self.scenario, r, self.twin, self.q_wp)

    def record(self, x) -> TrajectoryRecord:
        return self.evaluator.evaluate(self.command(x))

    def _tro_record(self, x) -> tuple[TrajectoryRecord, float]:
        """TRO's record at ratios ``x``, and 0; or, where no time scaling within the work limit meets the limits
        (a spline through these ratios whose static torques alone break them), the record at the longest duration
        allowed, which still breaks them, and :data:`TRO_UNSCALABLE_C` on top: an infeasible point, not an error."""
        try:
            return self.record(x), 0.0
        except ScenarioError as exc:
            if not str(exc).startswith(("the limits cannot be met", "time scaling did not converge")):
                raise
        r = self.intervals(x)
        longest = budget.current().trajectory_s
        scale = longest / r.sum()
        while (r * scale).sum() > longest:  # the work limit's own check: the scaled sum may round above it
            scale = np.nextafter(scale, 0.0)
        return self.evaluator.evaluate(command_at(self.scenario, r * scale, self.twin, self.q_wp)), TRO_UNSCALABLE_C

    def _admissible(self, x) -> tuple[np.ndarray, float]:
        """``x`` itself, or for TRO ratios whose last one, kappa - sum, is below the ratios' lower bound
        (``min_ratio_s``; the box bounds cannot keep the sum below kappa with three or more intervals): the ratios
        scaled back to leave it that much, and how far (s) ``x`` was outside, which the cost is charged for
        (:data:`TRO_OUTSIDE_C_PER_S`) so that the simplex turns back."""
        x = np.asarray(x, float)
        floor = max(self.min_ratio_s, 1e-4)
        if self.method != "tro" or KAPPA_S - x.sum() >= floor:
            return x, 0.0
        xs = x * (KAPPA_S - floor) / x.sum()
        return xs, float(np.linalg.norm(x - xs))

    def __call__(self, x) -> float:
        return self.point(x).cost_C

    @property
    def can_bound(self) -> bool:
        """Whether :meth:`bounded` can stop an evaluation early: ITO on an evaluator whose partial evaluations bound its
        cost from below (RobustEvaluator with the largest J^P: ``bounds_cost``)."""
        return self.method == "ito" and bool(getattr(self.evaluator, "bounds_cost", False))

    def bounded(self, x, limit: float, strict: bool = False) -> float:
        """Nelder-Mead's trial point (:func:`plir_twin.optimise.neldermead.minimize`'s ``bounded``): its cost, or a lower
        bound of it already at or above ``limit`` (above it with ``strict``), which rejects it; such a point's record
        and trace entry say so (``complete`` false) and it is completed if it is asked for again or could be the best
        (:meth:`points`)."""
        return self.point(x, limit, strict).cost_C

    def point(self, x, limit: float | None = None, strict: bool = False) -> Point:
        """The evaluated point at ``x``: its cost (J or J^P, plus the clearance penalty with a constraint), record,
        clearance and what it breaks (cached: a point is evaluated once; with ``limit`` and :attr:`can_bound`, a point
        may stop early, see :meth:`bounded`)."""
        key = tuple(np.round(np.asarray(x, float), 12))
        known = self._cache.get(key)
        if known is not None and (key not in self._partial or (limit is not None and _rejects(known.cost_C, limit, strict))):
            return known
        xe, outside = self._admissible(x)
        if self.can_bound and (limit is not None or key in self._partial):
            rec, measured = self._bounded_record(key, xe, limit, strict)
            unscalable = 0.0
        else:
            rec, unscalable = self._tro_record(xe) if self.method == "tro" else (self.record(xe), 0.0)
            measured = None
        total, measured, penalty = self._total(rec, outside, unscalable, measured)
        problems = (self.constraint.problems(rec, measured) if self.constraint is not None
                    else [f"{k} limit broken (ratio {rec.limit_ratio[k]:.3f})" for k in broken_limits(rec)])
        self._cache[key] = p = Point(list(map(float, key)), total, rec, measured, problems)
        if known is not None:  # an early-stopped point gone on with: its trace entry, as it now is
            ev = self.trace[self._trace_at[key]]
            ev.cost_C, ev.complete = total, key not in self._partial
            return p
        self._trace_at[key] = len(self.trace)
        self.trace.append(Evaluation(list(map(float, x)), rec.interval_times_s.tolist(), rec.charge_C, total, broken_limits(rec),
                                     rec.duration_s, {k: v.obstacles.distance_m for k, v in measured.items()}, penalty,
                                     key not in self._partial))
        self.on_evaluation()
        return p

    def _total(self, rec: TrajectoryRecord, outside: float, unscalable: float, measured: dict | None) -> tuple[float, dict, float]:
        """(the cost of ``rec`` with the clearance penalty, its measured clearances, that penalty)."""
        c = cost_on(self.evaluator, rec, self.method) + TRO_OUTSIDE_C_PER_S * outside + unscalable
        if self.constraint is None:
            return c, {}, 0.0
        measured = self.constraint.measure(rec) if measured is None else measured
        penalty = self.constraint.penalty_C(measured)
        return c + penalty, measured, penalty

    def _bounded_record(self, key: tuple, xe, limit: float | None, strict: bool) -> tuple[TrajectoryRecord, dict | None]:
        """The evaluator's record at ``xe``, stopped early once its cost (a lower bound so far) rejects it against
        ``limit``, or gone on with to the end (``limit`` None) where an earlier call stopped; and the nominal path's
        measured clearances (the same on every partial record)."""
        held: list = []

        def stop(rec: TrajectoryRecord) -> bool:
            total, measured, _ = self._total(rec, 0.0, 0.0, held[0] if held else None)
            held[:] = [measured]
            return _rejects(total, limit, strict)

        part = self._partial.pop(key, None)
        rec, part = self.evaluator.evaluate_bounded(self.command(xe) if part is None else part.command, None if limit is None else stop, part)
        if not part.complete(self.evaluator.samples):
            self._partial[key] = part
        return rec, (held[0] if held else None)

    def points(self) -> list[Point]:
        """Every evaluated point. A point stopped early (:meth:`bounded`) is gone on with first where it could be the
        best (guard.best_point: the best feasible, else the best): where it may be feasible and its bound is at most
        the best complete feasible point's cost, or no complete point is feasible and it may be or its bound is at
        most the best's. So the best point is the one a complete evaluation of every point gives."""
        while self._partial:
            done = [p for k, p in self._cache.items() if k not in self._partial]
            best = best_point(done) if done else None
            todo = [k for k in self._partial if best is None or _may_beat(self._cache[k], best)]
            if not todo:
                break
            self.point(self._cache[todo[0]].x)
        return list(self._cache.values())

    def best(self) -> tuple[tuple, TrajectoryRecord]:
        """The lowest-cost point evaluated (feasible or not) and its record."""
        p = min(self._cache.values(), key=lambda p: p.cost_C)
        return tuple(p.x), p.record


def optimise(
    scenario: Scenario,
    method: str = "ito",
    model: str | Evaluator = "id",
    params: Params | None = None,
    options: Options | None = None,
    x0=None,
    step: float | None = None,
    bounds: tuple[float, float] | None = None,
    xatol: float = 1e-3,
    fatol: float = 1e-3,
    max_evaluations: int = 400,
    clearance: bool = True,
    progress: Progress | None = None,
) -> OptimisationResult:
    """Minimise the charge of a manoeuvre over its interval times (Sections 4.1.3, 4.2.3), with the guardrails of
    the module docstring.

    ``model``: an :class:`~plir_twin.sim.evaluator.Evaluator`, or its name ("id", "full") with
    ``params`` and the closed loop's ``options``. ``clearance=False`` leaves the clearance constraint out of the
    cost (the dissertation's J / J^P alone); the result's clearance is still measured and judged.
    ``max_evaluations`` bounds every evaluation: the starts tried, the simplex's and the bound probes; ``progress``
    (:mod:`plir_twin.progress`) counts them against it, with the best cost so far.
    """
    t0 = time.perf_counter()
    ev = evaluator(model, params, options)
    if len(scenario.waypoints) < 3 and method == "tro":
        raise ScenarioError("TRO needs at least three waypoints (two intervals): with one interval there is no ratio to optimise")
    constraint = Constraint(scenario, ev)
    obj = Objective(scenario, method, ev, constraint if clearance else None)
    with task(progress, max_evaluations, f"{method.upper()} evaluations") as bar:
        obj.on_evaluation = lambda: bar.update(1, best=f"{min(e.cost_C for e in obj.trace):.3f} C")
        return _optimise(obj, scenario, method, ev, constraint, clearance, t0, x0, step, bounds, xatol, fatol, max_evaluations)


def _optimise(obj, scenario, method, ev, constraint, clearance, t0, x0, step, bounds, xatol, fatol, max_evaluations) -> OptimisationResult:
    """The body of :func:`optimise` once its objective exists."""
    nvar, lo, hi, guess, h = _domain(obj, method, x0, step, bounds)
    baseline_cmd = solve(scenario, obj.twin).command
    candidates = [guess] + _start_candidates(method, obj.n, baseline_cmd.interval_times_s, lo, hi)
    start, start_note = pick_start(candidates, obj.point)
    simplex = np.vstack([start.x] + [np.clip(np.asarray(start.x) + h * e, lo, hi) for e in np.eye(nvar)])
    res = neldermead.minimize(  # scipy's Nelder-Mead, each trial point told the threshold it must beat (neldermead.py)
        obj, np.asarray(start.x), bounds=[(lo, hi)] * nvar, initial_simplex=simplex, xatol=xatol, fatol=fatol,
        maxfev=max(1, max_evaluations - len(obj.trace) - 2 * nvar),  # in all: starts, simplex, bound probes
        bounded=obj.bounded if obj.can_bound else None,
    )
    best, pushed = _settle(obj, lo, hi, "ratio r'" if method == "tro" else "interval")
    if not clearance:  # judged with the clearance all the same
        best = Point(best.x, best.cost_C, best.record, constraint.measure(best.record), [])
        best.problems = constraint.problems(best.record, best.clearance)
    success, reason = guard(start, best, start_note=start_note, pushed=pushed, converged=bool(res.success), search_note=str(res.message))
    baseline = ev.evaluate(baseline_cmd)
    return OptimisationResult(
        method=method, model=ev.name, record=best.record, x=list(map(float, best.x)), cost_C=float(best.cost_C),
        evaluations=len(obj.trace), iterations=int(res.nit), baseline=baseline, trace=obj.trace, wall_s=time.perf_counter() - t0,
        success=success, message=str(res.message), reason=reason, start=start, start_note=start_note,
        given_start=None if np.allclose(start.x, guess) else list(map(float, guess)), best=best,
        clearance_required_m=constraint.required_m if scenario.obstacles else None, objective=objective_of(ev),
    )


def _domain(obj: Objective, method: str, x0, step, bounds):
    """Number of variables, bounds, the initial guess and step (Sections 4.1.3, 4.2.3)."""
    nvar = obj.n - 1 if method == "tro" else obj.n
    if method == "tro":
        lo, hi = bounds or TRO_BOUNDS
        if nvar > 1 and bounds is None:  # the same 15%..85% of an equal share, for more than two intervals
            share = KAPPA_S / obj.n
            lo, hi = 0.3 * share, 1.7 * share
        # scipy clips Nelder-Mead's points into the bounds, so a simplex with a vertex on a bound
        # collapses at its first reflection; start 10% of the span inside and step 80% across it
        span = hi - lo
        obj.min_ratio_s = lo  # the last ratio kappa - sum(r') keeps the others' lower bound
        guess = np.full(nvar, lo + 0.1 * span) if x0 is None else np.asarray(x0, float)
        h = 0.8 * span if step is None else step
    else:
        lo, hi = bounds or ITO_BOUNDS
        guess = np.full(nvar, ITO_GUESS) if x0 is None else np.asarray(x0, float)
        h = ITO_STEP if step is None else step
    if guess.shape != (nvar,):
        raise ScenarioError(f"initial guess needs {nvar} values, got {guess.size}")
    if np.any(guess < lo) or np.any(guess > hi):
        raise ScenarioError(f"initial guess {guess.tolist()} lies outside the bounds [{lo}, {hi}]")
    return nvar, lo, hi, guess, h


def _start_candidates(method: str, n: int, baseline_r, lo: float, hi: float) -> list[np.ndarray]:
    """Replacement starts, tried in order where the given one is not feasible: TRO, equal ratios and the middle of
    the bounds; ITO, the time-scaled baseline's interval times and 1.25, 1.5, 2 and 3 times them, clipped into the
    bounds (slower is gentler on every limit and lets the closed loop lag less)."""
    if method == "tro":
        return [np.clip(np.full(n - 1, KAPPA_S / n), lo, hi), np.full(n - 1, (lo + hi) / 2)]
    r = np.asarray(baseline_r, float)
    out = []
    for f in (1.0, 1.25, 1.5, 2.0, 3.0):
        c = np.clip(f * r, lo, hi)
        if not any(np.allclose(c, o) for o in out):
            out.append(c)
    return out


def _settle(obj: Objective, lo: float, hi: float, label: str) -> tuple[Point, list[str]]:
    """The best feasible point evaluated and the bounds it was pushed against: each variable on a bound is probed
    1% of the span inside; if that costs more, the cost still falls towards the bound."""
    best = best_point(obj.points())
    for i, b, inward in at_bounds(best.x, lo, hi):
        x = np.array(best.x)
        x[i] = b + inward * 0.01 * (hi - lo)
        obj.point(x)
    new = best_point(obj.points())
    if new is not best:  # a probe was better: settle there (its own bounds are not probed again)
        best = new
    pushed = []
    for i, b, inward in at_bounds(best.x, lo, hi):
        x = np.array(best.x)
        x[i] = b + inward * 0.01 * (hi - lo)
        if obj.point(x).cost_C > best.cost_C:
            pushed.append(f"{label} {i + 1} at its {'lower' if inward > 0 else 'upper'} bound {b:g} s, where the cost still falls")
    return best, pushed
