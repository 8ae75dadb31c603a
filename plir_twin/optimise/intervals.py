"""Trajectory optimisation (Chapter 4): TRO and ITO with Nelder-Mead, on the ID or the closed-loop model.

TRO, time ratio optimisation (Section 4.1): the variables are the first n - 1 unscaled interval
ratios r'; the last is kappa minus their sum (eq. 4.2). Each evaluation time-scales the
trajectory to the limits (Section 2.3.4) and the cost is its charge J (eq. 2.33).

ITO, interval time optimisation (Section 4.2): the variables are the interval times r
themselves, not scaled; the cost is J^P (eq. 4.3), J plus penalties for violated limits.

The model is an :class:`~plir_twin.sim.evaluator.Evaluator`: the ID model gives J and the limits
itself; the closed-loop twin rolls the command out (time-scaled on the ID model for TRO, as given for
ITO) and J and the limit penalties come from that rollout. The cost rule is
:func:`plir_twin.sim.evaluator.cost`. The result carries the optimal command.

Nelder-Mead is scipy's, with bounds and the initial simplex of Sections 4.1.3 / 4.2.3 (a vertex
at the initial guess and one more per variable, one initial step further). ``evaluations``
counts cost evaluations (scipy's nfev, each one a trajectory solve or rollout, a cache hit
not counted); ``iterations`` counts Nelder-Mead iterations (nit). The dissertation's
"iterations" are, from its figures, the cost evaluations it plots.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from plir_twin.exceptions import ScenarioError
from plir_twin.params import Params
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.evaluator import METHODS, Evaluator, cost, evaluator
from plir_twin.sim.record import TrajectoryRecord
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
    cost_C: float  # J (TRO) or J^P (ITO)
    violated: list[str]
    duration_s: float


@dataclass
class OptimisationResult:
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
    message: str = ""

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

    def summary(self) -> dict:
        out = self.record.summary()
        out["optimiser"] = {
            "method": self.method,
            "model": self.model,
            "x": self.x,
            "cost_C": self.cost_C,
            "evaluations": self.evaluations,
            "iterations": self.iterations,
            "baseline_charge_C": self.baseline_charge_C,
            "baseline_duration_s": self.baseline.duration_s,
            "baseline_interval_times_s": self.baseline.interval_times_s.tolist(),
            "charge_reduction": self.reduction,
            "success": self.success,
            "message": self.message,
            "wall_s": self.wall_s,
            "trace": [e.__dict__ for e in self.trace],
        }
        return out


class Objective:
    """J or J^P of interval variables on one evaluator, with every evaluation recorded (and cached)."""

    def __init__(self, scenario: Scenario, method: str, model: Evaluator):
        if method not in METHODS:
            raise ScenarioError(f"method must be 'tro' or 'ito', got {method!r}")
        self.scenario, self.method, self.evaluator = scenario, method, model
        self.params = model.params
        self.q_wp = waypoint_angles(id_model(self.params, scenario.gripper).kin, scenario.waypoints, scenario.source)
        self.n = len(self.q_wp) - 1
        self.trace: list[Evaluation] = []
        self._cache: dict[tuple, tuple[float, TrajectoryRecord]] = {}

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
            return solve(self.scenario, self.params, unscaled_intervals=r, waypoint_q=self.q_wp).command
        return command_at(self.scenario, r, self.params, self.q_wp)

    def record(self, x) -> TrajectoryRecord:
        return self.evaluator.evaluate(self.command(x))

    def __call__(self, x) -> float:
        key = tuple(np.round(np.asarray(x, float), 12))
        if key in self._cache:
            return self._cache[key][0]
        rec = self.record(x)
        c = cost(rec, self.method)
        violated = [k for k in LIMITS if rec.limit_ratio[k] > 1.0]
        self.trace.append(Evaluation(list(map(float, x)), rec.interval_times_s.tolist(), rec.charge_C, c, violated, rec.duration_s))
        self._cache[key] = (c, rec)
        return c

    def best(self) -> tuple[tuple, TrajectoryRecord]:
        key = min(self._cache, key=lambda k: self._cache[k][0])
        return key, self._cache[key][1]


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
) -> OptimisationResult:
    """Minimise the charge of a manoeuvre over its interval times (Sections 4.1.3, 4.2.3).

    ``model``: an :class:`~plir_twin.sim.evaluator.Evaluator`, or its name ("id", "full") with
    ``params`` and the closed loop's ``options``.
    """
    t0 = time.perf_counter()
    ev = evaluator(model, params, options)
    if len(scenario.waypoints) < 3 and method == "tro":
        raise ScenarioError("TRO needs at least three waypoints (two intervals): with one interval there is no ratio to optimise")
    obj = Objective(scenario, method, ev)
    nvar = obj.n - 1 if method == "tro" else obj.n
    if method == "tro":
        lo, hi = bounds or TRO_BOUNDS
        if nvar > 1 and bounds is None:  # the same 15%..85% of an equal share, for more than two intervals
            share = KAPPA_S / obj.n
            lo, hi = 0.3 * share, 1.7 * share
        # scipy clips Nelder-Mead's points into the bounds, so a simplex with a vertex on a bound
        # collapses at its first reflection; start 10% of the span inside and step 80% across it
        span = hi - lo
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
    simplex = np.vstack([guess] + [np.clip(guess + h * e, lo, hi) for e in np.eye(nvar)])
    res = minimize(
        obj,
        guess,
        method="Nelder-Mead",
        bounds=[(lo, hi)] * nvar,
        options={"initial_simplex": simplex, "xatol": xatol, "fatol": fatol, "maxfev": max_evaluations},
    )
    key, best = obj.best()
    baseline = ev.evaluate(solve(scenario, ev.params).command)
    return OptimisationResult(
        method=method,
        model=ev.name,
        record=best,
        x=list(map(float, key)),
        cost_C=float(obj._cache[key][0]),
        evaluations=len(obj.trace),
        iterations=int(res.nit),
        baseline=baseline,
        trace=obj.trace,
        wall_s=time.perf_counter() - t0,
        success=bool(res.success),
        message=str(res.message),
    )
