"""Spatio-temporal optimisation: the intermediate waypoints' positions and the interval times together (issue 16).

The extension of ITO the dissertation pointed to (Sections 2.6.2, 4.4, 7.1). Variables: the n - 1 intermediate
waypoints' (x, y, z) (m, each within +-``box_m`` of its start, inside the admissible region of Figure 3.9, reachable
by IK) and the n interval times r (s, ITO's bounds of Section 4.2.3). Cost: J^P (eq. 4.3, C) on any evaluator plus the
clearance constraint of :mod:`plir_twin.optimise.guard`. Search: CMA-ES (the ``cma`` package) with IPOP restarts, a
generation per :meth:`~plir_twin.sim.evaluator.Evaluator.evaluate_batch` (or scipy's differential evolution); seeded,
so the same seed gives the same result. ``search="slsqp"`` (the ID model only): scipy's SLSQP on J with the limits
and the clearance in parts of the path as constraints, forward differences in one batch per iteration (issue 28:
a ninth of CMA-ES's evaluations on the clamp); deterministic. Settings, stopping rules, guardrails and what was measured:
docs/optimisation.md#spacetime-optimisespacetimepy.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import cma  # imported here, not per call: it imports matplotlib.pyplot (about a second)
import numpy as np

from plir_twin import budget
from plir_twin.exceptions import ScenarioError
from plir_twin.model.twin import as_twin
from plir_twin.optimise.guard import Constraint, Point, at_bounds, broken_limits, guard, pick_start
from plir_twin.optimise.intervals import ITO_BOUNDS, ResultViews, _start_candidates
from plir_twin.optimise.spacetime_batch import CLEARANCE_SCALE_M, Batch
from plir_twin.params import Params
from plir_twin.plan.graph import BOUNDS, Workspace
from plir_twin.progress import Progress, task
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import WINDOW, Evaluator, IDModelEvaluator, evaluator, objective_of, twin_of
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import id_model, solve, waypoint_angles

BOX_M = 0.1  # +- per axis round each intermediate waypoint's start (module docstring)
MAX_BOX_M = 0.5
MIN_POPULATION = 4  # CMA-ES recombines the best half: at least two parents
SIGMA_WAYPOINT_M = 0.01  # initial step of a waypoint's coordinate (module docstring)
SIGMA_TIME_S = 0.05  # initial step of an interval time
RESTARTS = 2  # CMA-ES restarts from the best point, the population doubled each time (IPOP)
MAX_GENERATIONS = 120  # all runs together
STALL_GENERATIONS = 12
STALL_TOL = 1e-3
REDRAWS = 5
PROBE = 0.01  # bound probe, of the span
SEARCHES = ("cma", "de", "slsqp")
SLSQP_WINDOWS = 10  # the clearance constraint's parts (plir_twin.plan.clearance.ClearanceChecker.paths_windows)
SLSQP_STEP = 0.05  # finite-difference step, of steps()' per-type step: 0.5 mm, 2.5 ms
SLSQP_RESTORE_STEP = 1.0  # while the commanded path penetrates a box: 1 cm, 50 ms (the depth is flat over tenths of a mm)
SLSQP_LIMIT_MARGIN = 1e-3  # the limit ratios SLSQP aims at: 1 - this
SLSQP_CLEARANCE_MARGIN_M = 5e-5  # and the clearance: the required one + this
SLSQP_SAVE_C = 0.01  # stop at a feasible iterate whose J moved less than this (C) over the last SLSQP_STALL iterations
SLSQP_STALL = 2
SLSQP_UNIT_M = 0.01  # the variables' units in SLSQP's space: a waypoint's coordinate in cm
SLSQP_UNIT_S = 0.05  # and an interval time in 50 ms (steps() of these over their spans)
__all__ = ["Batch", "Generation", "Space", "SpacetimeResult", "after_ito", "breaks", "check_clearance_reachable", "default_population",
           "default_workers", "ito_json", "optimise", "space", "steps"]


@dataclass
class Generation:
    """One generation of the search."""

    index: int
    evaluations: int  # rollouts (or ID evaluations) so far, the start's included
    best_C: float  # the best cost so far (feasible points first)
    generation_best_C: float
    median_C: float
    feasible: int  # feasible points in this generation
    sigma: float | None = None  # CMA-ES's step size (normalised)
    run: int = 0  # 0: the first CMA-ES run, 1..: its restarts


@dataclass
class Space:
    """The decision variables: ``n_wp`` intermediate waypoints (3 each), then ``n`` interval times; bounds."""

    scenario: Scenario
    lo: np.ndarray
    hi: np.ndarray
    physical_lo: np.ndarray  # True where a lower bound is the admissible region's or the workspace's face
    physical_hi: np.ndarray
    n_wp: int
    n: int

    @property
    def dim(self) -> int:
        return len(self.lo)

    def decode(self, u) -> tuple[np.ndarray, np.ndarray]:
        """Normalised variables -> (waypoints (n + 1, 3), interval times (n,))."""
        x = self.lo + np.clip(np.asarray(u, float), 0.0, 1.0) * (self.hi - self.lo)
        w = np.array(self.scenario.waypoints, float)
        w[1:-1] = x[: 3 * self.n_wp].reshape(-1, 3)
        return w, x[3 * self.n_wp:]

    def encode(self, waypoints, times) -> np.ndarray:
        x = np.concatenate([np.asarray(waypoints, float)[1:-1].ravel(), np.asarray(times, float)])
        span = np.where(self.hi > self.lo, self.hi - self.lo, 1.0)
        return np.clip((x - self.lo) / span, 0.0, 1.0)

    def physical(self, u) -> list[float]:
        w, r = self.decode(u)
        return [float(v) for v in np.concatenate([w[1:-1].ravel(), r])]

    def label(self, i: int) -> str:
        if i < 3 * self.n_wp:
            return f"waypoint {i // 3 + 1} {'xyz'[i % 3]}"
        return f"interval {i - 3 * self.n_wp + 1}"


def space(scenario: Scenario, box_m: float = BOX_M, time_bounds=ITO_BOUNDS) -> Space:
    """The variables' bounds (module docstring); a box that leaves a waypoint no admissible point is bad input."""
    if not 0.0 < box_m <= MAX_BOX_M:
        raise ScenarioError(f"waypoint box: must be > 0 and <= {MAX_BOX_M:g} m, got {box_m:g}")
    w = np.asarray(scenario.waypoints, float)
    if len(w) < 2:
        raise ScenarioError(f"{scenario.source}: waypoints: need at least two waypoints")
    lo_ws = np.array([b[0] for b in BOUNDS])
    hi_ws = np.array([b[1] for b in BOUNDS])
    hi_ws[0] = min(hi_ws[0], 0.0)  # admissible: x <= 0
    lo_ws[1] = max(lo_ws[1], 0.0)  # and y >= 0
    lo, hi, plo, phi = [], [], [], []
    for i, p in enumerate(w[1:-1], start=1):
        a, b = np.maximum(p - box_m, lo_ws), np.minimum(p + box_m, hi_ws)
        if np.any(a > b) or not Workspace.admissible(np.clip(p, a, b))[0]:
            raise ScenarioError(f"{scenario.source}: waypoints[{i}] {tuple(round(float(v), 3) for v in p)}: its +-{box_m:g} m box leaves "
                                f"no admissible point (the workspace {BOUNDS}, x <= 0, y >= 0)")
        lo.append(a), hi.append(b), plo.append(a > p - box_m), phi.append(b < p + box_m)
    t_lo, t_hi = time_bounds
    n = len(w) - 1
    cat = lambda parts, tail: np.concatenate([np.ravel(parts), np.full(n, tail)]) if parts else np.full(n, tail)  # noqa: E731
    return Space(scenario, cat(lo, t_lo).astype(float), cat(hi, t_hi).astype(float), cat(plo, False).astype(bool),
                 cat(phi, False).astype(bool), len(w) - 2, n)


def check_clearance_reachable(scenario: Scenario, params: Params, required_m: float) -> None:
    """Refuse a clearance no path can meet: the first or last waypoint's pose is already closer to a box."""
    if not scenario.obstacles or required_m <= 0:
        return
    from plir_twin.plan.clearance import checker_for

    twin = as_twin(params, scenario.gripper)
    checker = checker_for(scenario, twin)
    kin = id_model(twin).kin
    q_wp = waypoint_angles(kin, np.asarray(scenario.waypoints)[[0, -1]], scenario.source)
    m = checker.model
    for label, q in (("first", q_wp[0]), ("last", q_wp[-1])):
        qpos = np.zeros(m.nq)
        qpos[m.joint("line_rotation").qposadr[0]] = kin.line_rotation(q)
        for j, name in enumerate(twin.joints):
            qpos[m.joint(f"{name}_motor").qposadr[0]] = q[j]
        d = {k: v for k, v in checker.distances_at(qpos, on_line_ends=True).items() if k[1] != "line"}
        (part, obstacle), dist = min(d.items(), key=lambda kv: kv[1])
        if dist < required_m:
            raise ScenarioError(f"{scenario.source}: avoidance.clearance {required_m:g} m cannot be met by any path: at the {label} waypoint "
                                f"the {part} is {dist * 1000:.1f} mm from the {obstacle}")


def default_workers(model: Evaluator) -> int:
    """Processes that compute a generation's points. For the ID model itself (its points are computed one by one in
    Python): the cores not already busy, as ``make -l`` judges it (the available cores less the one-minute load
    average, rounded; at least 1): on two idle cores a generation is computed in two processes, on a loaded machine
    in this one, where a second process would only queue for a core (measured on the shared 2-core machine: 3.6 s
    against 2.2 s at a load of 3). The closed loop already steps a generation in ``mujoco.batch``'s threads, and an
    evaluator of another type, a subclass included, keeps its own ``evaluate_batch``: 1."""
    if type(model) is not IDModelEvaluator:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        load = os.getloadavg()[0]
    except OSError:  # not available here: assume the machine is busy
        return 1
    return max(1, min(cores, int(cores - load + 0.5)))


@dataclass
class SpacetimeResult(ResultViews):
    method: str
    model: str
    record: TrajectoryRecord
    x: list[float]  # the optimum's physical variables: intermediate waypoints (m), then interval times (s)
    cost_C: float
    evaluations: int
    generations: int
    baseline: TrajectoryRecord
    start: Point
    start_note: str
    start_waypoints: list
    best: Point
    success: bool
    reason: str
    message: str
    history: list[Generation] = field(default_factory=list)
    trace: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    cpu_s: float = 0.0  # this process's CPU time over the same span (time.process_time)
    seed: int = 0
    population: int = 0
    search: str = "cma"
    restarts: int = RESTARTS
    box_m: float = BOX_M
    bounds: dict = field(default_factory=dict)
    clearance_required_m: float | None = None
    start_x: list[float] = field(default_factory=list)
    ito: dict | None = None  # the guarded ITO run it started from (after_ito), as optimiser.ito
    objective: str = WINDOW  # what was minimised: J^P, or its settled form (plir_twin.sim.evaluator.OBJECTIVES)

    @property
    def waypoints(self) -> np.ndarray:
        return np.asarray(self.record.waypoints)

    def displacements_m(self) -> list[float]:
        """How far each intermediate waypoint moved from its start (m)."""
        a, b = np.asarray(self.start_waypoints)[1:-1], self.waypoints[1:-1]
        return np.linalg.norm(b - a, axis=1).tolist()

    def summary(self) -> dict:
        out = self.record.summary()
        out["optimiser"] = {
            "method": self.method, "model": self.model, **self.objective_json(), "search": self.search, "seed": self.seed, "population": self.population,
            "restarts": self.restarts,
            "x": self.x, "cost_C": self.cost_C, "start_cost_C": self.start.cost_C, "evaluations": self.evaluations,
            "iterations": self.generations, "generations": self.generations,
            "baseline_charge_C": self.baseline_charge_C, "baseline_duration_s": self.baseline.duration_s,
            "baseline_interval_times_s": self.baseline.interval_times_s.tolist(), "charge_reduction": self.reduction,
            "success": self.success, "reason": self.reason, "message": self.message,
            "start": {"x": self.start_x, "cost_C": self.start.cost_C, "feasible": self.start.feasible, "note": self.start_note},
            "start_waypoints": np.asarray(self.start_waypoints).tolist(), "waypoint_displacements_m": self.displacements_m(),
            "waypoint_box_m": self.box_m, "bounds": self.bounds, "clearance_required_m": self.clearance_required_m,
            "wall_s": self.wall_s, "cpu_s": self.cpu_s, "history": [g.__dict__ for g in self.history], "trace": self.trace,
            "start_from": "ito" if self.ito is not None else "scenario", "ito": self.ito,
        }
        out["clearance"] = self.best.clearance_json()
        return out


def _start(batch: Batch, sp: Space, scenario: Scenario, baseline_r, start_times) -> tuple[Point, str]:
    """The start: the given interval times (e.g. ITO's result), else the scenario's, then the baseline's and slower ones,
    all with the scenario's waypoints (the first feasible one, :func:`plir_twin.optimise.guard.pick_start`)."""
    lo, hi = float(sp.lo[-1]), float(sp.hi[-1])
    cands = []
    for given in (start_times, scenario.interval_times):
        if given is not None:
            r = np.asarray(given, float)
            if r.shape != (sp.n,):
                raise ScenarioError(f"start interval times need {sp.n} values, got {r.size}")
            cands.append(np.clip(r, lo, hi))
    cands += _start_candidates("ito", sp.n, baseline_r, lo, hi)

    def point(r):
        p = batch.evaluate([sp.encode(scenario.waypoints, r)])[0]
        if p is None:
            raise ScenarioError(f"{scenario.source}: the scenario's waypoints cannot be reached by IK")
        return p

    return pick_start(cands, point)


def _stalled(history: list[Generation], window: int = STALL_GENERATIONS) -> bool:
    if len(history) <= window:
        return False
    old, new = history[-window - 1].best_C, history[-1].best_C
    return math.isfinite(old) and old - new <= STALL_TOL * max(abs(new), 1e-9)


def _costs(batch: Batch, us, worst: float) -> list[float]:
    """The search's costs of a generation: the point's, or (unreachable, unstable) above every costed point."""
    pts = batch.evaluate(us)
    finite = [p.cost_C for p in pts if p is not None and math.isfinite(p.cost_C)]
    top = max(finite + [worst]) * 2.0 + 1.0
    return [p.cost_C if p is not None and math.isfinite(p.cost_C) else top for p in pts]


def _record_generation(batch: Batch, history: list, us, sigma, progress) -> float:
    pts = [p for p in batch.evaluate(us) if p is not None and math.isfinite(p.cost_C)]
    costs = np.array([p.cost_C for p in pts]) if pts else np.array([batch.best().cost_C])
    best = batch.best().cost_C
    history.append(Generation(len(history) + 1, len(batch.order), float(best), float(costs.min()),
                              float(np.median(costs)), sum(p.feasible for p in pts), sigma))
    progress.update(1, best=f"{best:.3f} C")
    return best


def steps(sp: Space, sigma0: float | None = None, waypoint_m: float = SIGMA_WAYPOINT_M, time_s: float = SIGMA_TIME_S) -> list[float]:
    """CMA-ES's initial step of each normalised variable: ``sigma0`` of every span, or (``sigma0`` None, the default) per
    variable type, ``waypoint_m`` for a waypoint's coordinate and ``time_s`` for an interval time, each over its span."""
    if sigma0 is not None:
        return [float(sigma0)] * sp.dim
    span = np.where(sp.hi > sp.lo, sp.hi - sp.lo, 1.0)
    physical = np.where(np.arange(sp.dim) < 3 * sp.n_wp, waypoint_m, time_s)
    return np.minimum(physical / span, 0.5).tolist()


def _cma_run(batch: Batch, es, history: list, worst: float, progress, stall: int, run: int) -> bool:
    """One CMA-ES run until cma's own stop or stagnation (True when it stagnated)."""
    first = len(history)
    while not es.stop():
        us = es.ask()
        batch.prefetch(us)
        for i, u in enumerate(us):  # redraw the candidates IK cannot reach
            for _ in range(REDRAWS):
                if batch.reachable(u):
                    break
                u = us[i] = es.ask(1)[0]
        es.tell(us, _costs(batch, us, worst))
        _record_generation(batch, history, us, float(es.sigma), progress)
        history[-1].run = run
        if _stalled(history[first:], stall):
            return True
    return False


def _cma(batch: Batch, u0, seed: int, population: int, stds: list[float], max_generations: int, progress, stall: int,
         restarts: int = RESTARTS) -> tuple[list, bool, str]:
    """CMA-ES from ``u0``, then up to ``restarts`` restarts from the best point with the population doubled each time
    (IPOP, Auger and Hansen 2005), all within ``max_generations``: (history, converged, message). Converged: the last
    run stopped on cma's tolerances or stagnated, not on the generation budget; or the budget cut a restart short that
    had not lowered the best cost of the converged run before it by more than :data:`STALL_TOL` of itself (the result is
    then that converged run's point: a restart is a search for a better basin, and one that found none leaves it
    standing)."""
    rng = np.random.default_rng(seed)
    history: list[Generation] = []
    worst = batch.evaluate([u0])[0].cost_C
    notes = []
    settled = None  # the best cost when the last run that converged ended
    for run in range(restarts + 1):
        lam = population * 2 ** run
        opts = {"bounds": [0.0, 1.0], "popsize": lam, "seed": seed + 1 + run, "randn": lambda n_, d_: rng.standard_normal((n_, d_)),
                "verbose": -9, "verb_log": 0, "verb_disp": 0, "maxiter": max_generations - len(history), "tolfun": 1e-6, "tolx": 1e-4,
                "CMA_stds": list(stds)}
        es = cma.CMAEvolutionStrategy(list(u0), 1.0, opts)
        stalled = _cma_run(batch, es, history, worst, progress, stall, run)
        stop = {} if stalled else es.stop()
        converged = stalled or not ({"maxiter", "maxfevals"} & set(stop))
        why = (f"the best cost fell by less than {STALL_TOL:.0e} of itself in {stall} generations" if stalled
               else "; ".join(f"{k}: {v}" for k, v in stop.items()))
        best = batch.best().cost_C
        if not converged and settled is not None and settled - best <= STALL_TOL * max(abs(best), 1e-9):
            converged = True
            why += f"; it found nothing below run {run}'s converged {settled:.4g} C"
        notes.append(f"run {run + 1} (population {lam}): {why}")
        if len(history) >= max_generations or not converged:
            break
        settled = best
        u0 = np.array(batch.best().x)
    return history, converged, "; ".join(notes)


def _de(batch: Batch, u0, seed: int, population: int, max_generations: int, progress, stall: int) -> tuple[list, bool, str]:
    """scipy's differential evolution, vectorised: one batch per generation."""
    from scipy.optimize import differential_evolution

    history: list[Generation] = []
    worst = batch.evaluate([u0])[0].cost_C
    dim = len(u0)

    def f(U):
        us = [np.asarray(u) for u in np.atleast_2d(U.T)]
        batch.prefetch(us)
        return np.array(_costs(batch, us, worst))

    def callback(intermediate_result):
        _record_generation(batch, history, batch.last, None, progress)
        return _stalled(history, stall)

    res = differential_evolution(f, [(0.0, 1.0)] * dim, popsize=max(1, math.ceil(population / dim)), maxiter=max_generations,
                                 seed=np.random.default_rng(seed), x0=np.asarray(u0), polish=False, vectorized=True,
                                 updating="deferred", callback=callback, tol=1e-6, init="latinhypercube")
    converged = bool(res.success) or _stalled(history, stall)
    return history, converged, str(res.message)


class _Gradients:
    """SLSQP's functions on the variables in units of :func:`steps` (z = u / step): J and the constraints of
    :meth:`Batch.constraints` at a point (one evaluation), and their forward differences, the n perturbed points in
    one batch (a step back where the forward one leaves the box; a variable IK cannot move either way gets 0)."""

    def __init__(self, batch: Batch, sp: Space, unreachable_C: float):
        self.batch, self.S = batch, np.array(steps(sp, None, SLSQP_UNIT_M, SLSQP_UNIT_S))
        self.margin = None
        self.unreachable_C = unreachable_C
        self.values: dict[tuple, tuple] = {}
        self.gradients: dict[tuple, tuple] = {}

    def value(self, z) -> tuple[np.ndarray, Point | None, float, np.ndarray]:
        u = np.clip(self.S * np.asarray(z, float), 0.0, 1.0)
        k = self.batch.key(u)
        if k not in self.values:
            self.values[k] = (u,) + self._fg(self.batch.evaluate([u])[0])
        return self.values[k]

    def _fg(self, p: Point | None) -> tuple[Point | None, float, np.ndarray]:
        if p is None:  # IK cannot reach it: costlier than the start and infeasible
            return None, self.unreachable_C, -np.ones(len(self.margin))
        f, g = self.batch.constraints(p)
        return p, f, g - self.margin

    def gradient(self, z) -> tuple[np.ndarray, np.ndarray]:
        u, p, f0, g0 = self.value(z)
        k = self.batch.key(u)
        if k in self.gradients:
            return self.gradients[k]
        dist = None if p is None else p.clearance["commanded"].obstacles.distance_m
        h = self.S * (SLSQP_RESTORE_STEP if dist is not None and dist < 0 else SLSQP_STEP)
        sign = np.where(u + h <= 1.0, 1.0, -1.0)
        us = [u + sign[i] * h[i] * np.eye(len(u))[i] for i in range(len(u))]
        pts = self.batch.evaluate(us)
        df, dg = np.zeros(len(u)), np.zeros((len(g0), len(u)))
        for i, q in enumerate(pts):
            if q is not None and p is not None:
                _, f, g = self._fg(q)
                dz = sign[i] * h[i] / self.S[i]
                df[i], dg[:, i] = (f - f0) / dz, (g - g0) / dz
        self.gradients[k] = (df, dg)
        return df, dg


def _slsqp(batch: Batch, sp: Space, u0, max_iterations: int, progress, stall: int = SLSQP_STALL) -> tuple[list, bool, str]:
    """scipy's SLSQP from ``u0``: J subject to the limits and the clearance parts (:meth:`Batch.constraints`), finite
    differences in one batch per iteration (:class:`_Gradients`); stopped when the iterate is feasible and the last
    ``stall`` iterations moved its J by less than :data:`SLSQP_SAVE_C` (converged: a further step saves
    less), on SLSQP's own tolerance (converged) or after ``max_iterations`` (not). Deterministic: no random draw."""
    from scipy.optimize import minimize

    start = batch.evaluate([u0])[0]
    fn = _Gradients(batch, sp, 2.0 * start.record.charge_C + 1.0)
    n_g = len(batch.constraints(start)[1])
    fn.margin = np.full(n_g, SLSQP_LIMIT_MARGIN)
    fn.margin[2 * len(batch.twin.joints) + 1:] = SLSQP_CLEARANCE_MARGIN_M / CLEARANCE_SCALE_M
    fn.margin[-1] = 0.0  # the line: 0 required
    history: list[Generation] = []
    stalled = []

    def callback(intermediate_result=None):
        u, p, f, g = fn.value(intermediate_result.x)
        best = batch.best()
        history.append(Generation(len(history) + 1, len(batch.order), float(best.cost_C), float(f), float(f), int(p is not None and p.feasible)))
        progress.update(1, best=f"{best.cost_C:.3f} C")
        moved = [h.generation_best_C for h in history[-1 - stall:]]
        if len(moved) > stall and history[-1].feasible and max(moved) - min(moved) < SLSQP_SAVE_C:
            stalled.append(True)
            raise StopIteration

    z0 = np.asarray(u0, float) / fn.S
    res = minimize(lambda z: fn.value(z)[2], z0, jac=lambda z: fn.gradient(z)[0], method="SLSQP", callback=callback,
                   bounds=list(zip(np.zeros(sp.dim), 1.0 / fn.S)), options={"maxiter": max_iterations, "ftol": 1e-6},
                   constraints=[{"type": "ineq", "fun": lambda z: fn.value(z)[3], "jac": lambda z: fn.gradient(z)[1]}])
    if stalled:
        return history, True, (f"SLSQP: a feasible iterate, J moved by less than {SLSQP_SAVE_C:g} C in {stall} iterations "
                               f"({len(history)} iterations)")
    return history, bool(res.success), f"SLSQP: {res.message} ({len(history)} iterations)"


def _search(search: str, batch: Batch, sp: Space, u0, seed: int, pop: int, stds, max_generations: int, bar, stall: int,
            restarts: int) -> tuple[list, bool, str, int]:
    """The named search from ``u0``: (history, converged, message, the population it used)."""
    if search == "cma":
        return _cma(batch, u0, seed, pop, stds, max_generations, bar, stall, restarts) + (pop,)
    if search == "slsqp":
        return _slsqp(batch, sp, u0, max_generations, bar, stall) + (sp.dim,)  # a gradient's batch: the dimension's perturbed points
    return _de(batch, u0, seed, pop, max_generations, bar, stall) + (max(1, math.ceil(pop / sp.dim)) * sp.dim,)  # scipy's: a multiple of the dimension


def _settle(batch: Batch, sp: Space) -> tuple[Point, list[str]]:
    """The best feasible point and the box/time bounds the cost still falls towards (module docstring)."""
    def probes(p):
        out = []
        for i, b, inward in at_bounds(p.x, 0.0, 1.0, tol=1e-6):
            if (sp.physical_lo if inward > 0 else sp.physical_hi)[i]:
                continue
            u = np.array(p.x)
            u[i] = b + inward * PROBE
            out.append((i, inward, u))
        return out

    best = batch.best()
    first = [u for _, _, u in probes(best)]
    batch.prefetch(first)
    batch.evaluate(first)
    best = batch.best()
    pushed = []
    found = probes(best)
    batch.prefetch([u for _, _, u in found])
    for (i, inward, _), q in zip(found, batch.evaluate([u for _, _, u in found])):
        if q is None or q.cost_C > best.cost_C:
            bound = sp.lo[i] if inward > 0 else sp.hi[i]
            unit = "m" if i < 3 * sp.n_wp else "s"
            pushed.append(f"{sp.label(i)} at its {'lower' if inward > 0 else 'upper'} bound {bound:g} {unit}, where the cost still falls")
    return best, pushed


def breaks(p: Point, constraint: Constraint) -> list[str]:
    """What a point breaks, in short words: the limits by name, then ``clearance commanded``/``simulated`` (closer to a
    box than the clearance asked) and ``line commanded``/``simulated`` (into the line)."""
    out = broken_limits(p.record)
    for path, c in p.clearance.items():
        if c.obstacles.distance_m is not None and c.obstacles.distance_m < constraint.required_m:
            out.append(f"clearance {path}")
        if c.line.distance_m is not None and c.line.distance_m < 0:
            out.append(f"line {path}")
    return out


def default_population(dim: int) -> int:
    """cma's default, 4 + 3 ln d."""
    return 4 + int(3 * math.log(dim))


def optimise(scenario: Scenario, model: str | Evaluator = "full", params: Params | None = None, options: Options | None = None, *,
             seed: int = 0, population: int | None = None, max_generations: int = MAX_GENERATIONS, box_m: float = BOX_M,
             start_times=None, sigma0: float | None = None, search: str = "cma", stall_generations: int | None = None,
             restarts: int = RESTARTS, progress: Progress | None = None, workers: int | None = None) -> SpacetimeResult:
    """Minimise J^P (or its settled form: the evaluator's objective) over the intermediate waypoints and the interval
    times with the clearance constraint (module docstring). ``start_times``: the interval times to start from with the scenario's waypoints (ITO's result);
    ``stall_generations``: the stagnation window that counts as converged (default :data:`STALL_GENERATIONS`
    generations; for ``search="slsqp"`` :data:`SLSQP_STALL` iterations); ``workers``: processes computing a
    generation's points (default :func:`default_workers`; the result is the same with any number; ``slsqp``
    computes its batches in this process)."""
    t0, c0 = time.perf_counter(), time.process_time()
    if search not in SEARCHES:
        raise ScenarioError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
    if seed < 0:
        raise ScenarioError(f"seed must be >= 0, got {seed}")
    ev = evaluator(model, params, options)
    sp = space(scenario, box_m)
    pop = default_population(sp.dim) if population is None else int(population)
    if pop < MIN_POPULATION:
        raise ScenarioError(f"population must be >= {MIN_POPULATION} (CMA-ES recombines the best half of each generation), got {pop}")
    if max_generations < 1:
        raise ScenarioError(f"max_generations must be >= 1, got {max_generations}")
    if restarts < 0:
        raise ScenarioError(f"restarts must be >= 0, got {restarts}")
    budget.check_evaluations(pop, max_generations, restarts, f"spacetime ({search})")  # before any rollout
    constraint = Constraint(scenario, ev)
    check_clearance_reachable(scenario, twin_of(ev, scenario.gripper), constraint.required_m)
    if workers is not None and workers < 1:
        raise ScenarioError(f"workers must be >= 1, got {workers}")
    slsqp = search == "slsqp"
    stall_generations = (SLSQP_STALL if slsqp else STALL_GENERATIONS) if stall_generations is None else int(stall_generations)
    if slsqp and ev.closed_loop:
        raise ScenarioError("search 'slsqp' needs the ID model (--model id): its finite differences of a closed-loop rollout would be noise")
    batch = Batch(sp, ev, constraint, 1 if slsqp else default_workers(ev) if workers is None else workers, SLSQP_WINDOWS if slsqp else 0)
    baseline_cmd = solve(scenario, batch.twin).command
    start, start_note = _start(batch, sp, scenario, baseline_cmd.interval_times_s, start_times)
    with batch.parallel(), task(progress, max_generations, f"spacetime ({search}, population {pop})") as bar:
        history, converged, message, pop = _search(search, batch, sp, np.array(start.x), seed, pop, steps(sp, sigma0), max_generations, bar,
                                                   stall_generations, restarts)
        best, pushed = _settle(batch, sp)
    if slsqp:
        best = batch.confirmed(best)
    success, reason = guard(start, best, start_note=start_note, pushed=pushed, converged=converged, search_note=message)
    baseline = ev.evaluate(baseline_cmd)
    trace = [{"x": sp.physical(p.x), "cost_C": p.cost_C, "charge_C": p.record.charge_C, "feasible": p.feasible, "breaks": breaks(p, constraint),
              "limit_ratio": p.record.limit_ratio} for p in batch.order if p.record is not None]
    return SpacetimeResult(
        method="spacetime", model=ev.name, record=best.record, x=sp.physical(best.x), cost_C=float(best.cost_C),
        evaluations=len(batch.order), generations=len(history), baseline=baseline, start=start, start_note=start_note,
        start_waypoints=np.asarray(scenario.waypoints, float).tolist(), best=best, success=success, reason=reason, message=message,
        history=history, trace=trace, wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, seed=seed, population=pop, search=search,
        restarts=restarts, box_m=box_m,
        bounds={"low": sp.physical(np.zeros(sp.dim)), "high": sp.physical(np.ones(sp.dim))},
        clearance_required_m=constraint.required_m if scenario.obstacles else None, start_x=sp.physical(start.x), objective=objective_of(ev),
    )


def ito_json(ito) -> dict:
    """What a spacetime result says of the ITO run it started from."""
    o = ito.objective_json()
    return {"x": ito.x, "cost_C": ito.cost_C, "charge_C": ito.record.charge_C, "success": ito.success, "reason": ito.reason,
            "objective": o["objective"], "settled_charge_C": o["settled_charge_C"], "lag_m": o["lag_m"],
            "evaluations": ito.evaluations, "start_cost_C": ito.start.cost_C if ito.start is not None else None,
            "clearance": ito.best.clearance_json() if ito.best is not None else None, "wall_s": ito.wall_s}


def after_ito(scenario: Scenario, model: str | Evaluator = "full", params: Params | None = None, options: Options | None = None,
              **kwargs):
    """Guarded ITO (:func:`plir_twin.optimise.intervals.optimise`) on the model, then spacetime from its interval times
    and the scenario's waypoints: ``(ito_result, spacetime_result)``; ``kwargs`` go to :func:`optimise`."""
    from plir_twin.optimise.intervals import optimise as interval_optimise

    ev = evaluator(model, params, options)
    space(scenario, kwargs.get("box_m", BOX_M))  # bad input refused before ITO's work
    ito = interval_optimise(scenario, "ito", ev)
    st = optimise(scenario, ev, start_times=ito.x, **kwargs)
    st.ito = ito_json(ito)
    return ito, st
