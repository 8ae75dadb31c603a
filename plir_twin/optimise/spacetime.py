"""Spatio-temporal optimisation: the intermediate waypoints' positions and the interval times together (issue 16).

The dissertation optimised the interval times only (TRO, ITO: :mod:`plir_twin.optimise.intervals`) and called the
"true global charge minimisation" over both the temporal and the spatial components intractable for it (Sections
2.6.2, 7.1); it chose ITO because it extends to waypoint locations (Section 4.4). This is that extension.

Decision variables, for a manoeuvre of n intervals: the n - 1 intermediate waypoints' (x, y, z) and the n interval
times r. The first and last waypoints stay where they are (the gripper leaves and takes hold of the line there).

- **Waypoint box**: each intermediate waypoint moves within +-``box_m`` (default :data:`BOX_M`, 10 cm) per axis
  of its start position (the planner's or the scenario's), clipped to the planning workspace
  (:data:`plir_twin.plan.graph.BOUNDS`) and the admissible region of Figure 3.9 (x <= 0, below the line; y >= 0,
  on the side the gripper swings to; :meth:`plir_twin.plan.graph.Workspace.admissible`). 10 cm is the clamp's
  width: room to swing wider round an obstacle or to cut a corner the planner's 1 cm graph and inflation left,
  while the clearance constraint keeps the waypoints on the planner's side of the obstacle. It was 5 cm until
  measured: on the demo's front clamp pass the cheapest feasible points found move the first waypoint 5.5 cm
  inwards (y 0.13 -> 0.075 m, the planner's lateral swing cut), just outside a 5 cm box, whose best was its face. A
  box that leaves no admissible point is bad input (:class:`~plir_twin.exceptions.ScenarioError`).
- **Interval times**: ITO's bounds, [0.3, 2] s (Section 4.2.3).
- **Reachability**: every waypoint is solved by IK (each from the previous solution, as the solver does); a
  candidate IK cannot reach is redrawn (up to :data:`REDRAWS` times), then costed above every reachable point.
- **Cost**: J^P (eq. 4.3) on the chosen :class:`~plir_twin.sim.evaluator.Evaluator` (the ID model or the
  closed-loop twin), plus the clearance constraint of :class:`plir_twin.optimise.guard.Constraint` (the same
  continuous penalty ITO minimises, on the commanded path and, on the closed loop, the simulated one).
- **Feasibility of the clearance**: the path starts and ends at the first and last waypoints (held there on the
  closed loop), so when either pose is already closer to a box than the clearance asked, no path can meet it:
  bad input, refused before the search.

The search is CMA-ES (the ``cma`` package, Hansen) on the variables normalised to [0, 1] with cma's
``BoundTransform`` (solutions inside the bounds without clipping the distribution), population ``population``
(default cma's 4 + 3 ln d; at least :data:`MIN_POPULATION`). The initial step is set per variable type
(:func:`steps`): :data:`SIGMA_WAYPOINT_M` (1 cm) for a waypoint's coordinate and :data:`SIGMA_TIME_S` (0.05 s) for an
interval time, each over its own span (``sigma0`` instead gives every variable that fraction of its span, the old
0.1: 0.17 s on a time, too coarse round ITO's optimum, where the peak-current limit is a ridge). When a run
stagnates or meets cma's tolerances, the search restarts from the best point found with the population doubled,
up to ``restarts`` (default :data:`RESTARTS`) times (IPOP, Auger and Hansen 2005), all within ``max_generations``.
A whole generation is evaluated in one :meth:`~plir_twin.sim.evaluator.Evaluator.evaluate_batch` call (one
``mujoco.batch`` on the closed loop); on the ID model its points are computed in ``workers`` forked processes
(:class:`Batch`, :func:`default_workers`: the idle cores), each exactly as one process computes it. ``search="de"``
runs scipy's ``differential_evolution`` (``vectorized=True``, one batch per generation as well) instead, for
comparison. The random draws come from
``numpy.random.default_rng(seed)`` only: the same seed gives the same result.

Measured (closed loop, default parameters, from guarded ITO's result; a shared 2-core machine;
experiments/spacetime.py has the table and the evidence): on the demo's front clamp pass (ITO J = 17.01 C) the old
settings (5 cm, sigma0 0.1, one run, population 8, 30 generations) returned ITO's point (+0.0%, 73 rollouts); one run
with 10 cm found -9.7% or 0.0% (seeds 0, 1), with steps per type -2.1% or -6.5%; these defaults found -13.3%, -13.1%
and -12.5% (seeds 0, 1, 2; 2371-2551 rollouts, 99-251 s here; the 120 generations ran out in the third run of seeds 1
and 2: seed 1's had found nothing below its second run's converged point, so successful, seed 2's was still lowering
the cost, so not). Ranking feasibility first (Deb's rules) or with the current penalty as steep as the torque's (160 C
per unit) found less (-8.2..-10.4%): J^P's soft current term lets the search cross the current limit's ridge. None of
the 2371 points is feasible and 15% below ITO: the 17 at or below 14.46 C break the speed and current limits (9), also
the clearance (3), the current limit alone (2: the cheapest 14.40 C at ratio 1.148). With rigid gears (every backlash
0) ITO gives 15.59 C and spacetime 13.64 C, -19.8% against the default twin's ITO: the core's backlash current spikes
are what stop it. Elsewhere: the demo's rear -10.8%, clamp.toml -2.7% against ITO's infeasible 11.46 C (spacetime's
11.15 C keeps 12.0 mm), the jumper -36.9%, trajectories 1 and 2 -24.6% and -18.4%. The cost: 1361-2371 rollouts,
45-251 s per closed-loop case here; on the ID model clamp.toml takes 1426 evaluations for J = 3.57 C (seed 0; 3.0 s in one
process here at a load of 2-3, 480 evaluations/s; the old settings: 1.1 s, 235, 5.16 C; an online budget beside the
defaults: ``plir bench`` row (e)).

Stopping: cma's own tolerances, or stagnation (the best feasible cost fell by less than :data:`STALL_TOL` of itself
over the last :data:`STALL_GENERATIONS` generations of a run) end a run and count as converged; running out of
``max_generations`` during a run does not, except in a restart that has not lowered the best cost of the converged run
before it by more than :data:`STALL_TOL` of itself (that run's point stands). Guardrails as ITO's
(:func:`plir_twin.optimise.guard.guard`): the start (given interval times, e.g. ITO's result, with the scenario's
waypoints; else the scenario's times or the time-scaled baseline's and slower ones) is checked first; the result is
the best feasible evaluated point, never costlier than the start; a time or a box bound the result sits on while the
cost still falls towards it (one probe 1% of the span inside) is "a bound reached" (the admissible region's faces are
not: the path may not cross them); ``success`` is false with the reason otherwise.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import cma  # imported here, not per call: it imports matplotlib.pyplot (about a second)
import numpy as np

from plir_twin import budget
from plir_twin.exceptions import ReachabilityError, ScenarioError, SimulationError
from plir_twin.optimise.guard import Constraint, Point, at_bounds, broken_limits, guard, pick_start
from plir_twin.optimise.intervals import ITO_BOUNDS, ResultViews, _start_candidates
from plir_twin.params import Params
from plir_twin.plan.graph import BOUNDS, Workspace
from plir_twin.progress import Progress, task
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import Evaluator, IDModelEvaluator, cost, evaluator
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import command_at, id_model, solve, waypoint_angles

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
SEARCHES = ("cma", "de")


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

    checker = checker_for(scenario, params)
    kin = id_model(params, scenario.gripper).kin
    q_wp = waypoint_angles(kin, np.asarray(scenario.waypoints)[[0, -1]], scenario.source)
    m = checker.model
    for label, q in (("first", q_wp[0]), ("last", q_wp[-1])):
        qpos = np.zeros(m.nq)
        qpos[m.joint("line_rotation").qposadr[0]] = kin.line_rotation(q)
        for j, name in enumerate(id_model(params, scenario.gripper).joints):
            qpos[m.joint(f"{name}_motor").qposadr[0]] = q[j]
        d = {k: v for k, v in checker.distances_at(qpos, on_line_ends=True).items() if k[1] != "line"}
        (part, obstacle), dist = min(d.items(), key=lambda kv: kv[1])
        if dist < required_m:
            raise ScenarioError(f"{scenario.source}: avoidance.clearance {required_m:g} m cannot be met by any path: at the {label} waypoint "
                                f"the {part} is {dist * 1000:.1f} mm from the {obstacle}")


#: The batch a forked worker process computes points of (set in the parent just before the fork, :meth:`Batch.parallel`).
_FORKED: "Batch | None" = None


def _forked_points(keys) -> list:
    """In a worker process: ``(key, (status, point))`` of each key (:meth:`Batch.compute`)."""
    return [(k, _FORKED.compute(k) if _FORKED is not None else ("failed", None)) for k in keys]


def _forked_points_here(batch: "Batch", keys) -> list:
    """This process's share of a prefetch: as :func:`_forked_points`."""
    return [(k, batch.compute(k)) for k in keys]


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


class Batch:
    """The cost of normalised points, a generation at a time (cached: a point is evaluated once).

    With ``workers`` > 1 (the ID model, :func:`default_workers`), :meth:`prefetch` computes a generation's new points
    in forked worker processes (and this one) before the search looks at them, each point exactly as
    :meth:`evaluate` computes it (IK, command, :meth:`~plir_twin.sim.evaluator.Evaluator.evaluate`, the clearance
    constraint): a pure function of the point, so the results, their order and the evaluation count are the same
    with any number of workers; only the wall time changes."""

    def __init__(self, sp: Space, model: Evaluator, constraint: Constraint, workers: int = 1):
        self.space, self.model, self.constraint = sp, model, constraint
        self.params = model.params
        self.kin = id_model(self.params, sp.scenario.gripper).kin
        self.q_start = waypoint_angles(self.kin, sp.scenario.waypoints, sp.scenario.source)  # raises if the start is out of reach
        self.cache: dict[tuple, Point | None] = {}
        self.commands: dict[tuple, object] = {}
        self.order: list[Point] = []
        self._best: list[Point | None] = [None, None]  # the first cheapest point of order, feasible ones and all (best())
        self.last: list = []  # the normalised points of the last evaluate() call
        self.workers = max(1, int(workers))
        self.ready: dict[tuple, Point | None] = {}  # prefetched points (None: IK cannot reach), not yet taken by evaluate()
        self._pool = None

    def key(self, u) -> tuple:
        return tuple(np.round(np.clip(np.asarray(u, float), 0.0, 1.0), 12))

    def reachable(self, u) -> bool:
        """IK reaches every waypoint of ``u`` (cached)."""
        k = self.key(u)
        if k in self.cache:
            return self.cache[k] is not None
        if k in self.ready:
            if self.ready[k] is None:
                del self.ready[k]
                self.cache[k] = self.commands[k] = None
                return False
            return True
        return self._command(k) is not None

    def _build(self, k):
        """The command of the normalised point ``k``, None where IK cannot reach a waypoint. Each intermediate
        waypoint's IK starts from the start's solution there (the same branch); the ends keep the start's angles."""
        w, r = self.space.decode(k)
        q = self.q_start.copy()
        try:
            for i in range(1, len(w) - 1):
                q[i] = self.kin.ik(w[i], start=self.q_start[i]).q
        except ReachabilityError:
            return None
        sc = replace(self.space.scenario, waypoints=w, interval_times=tuple(map(float, r)))
        return command_at(sc, r, self.params, q)

    def _command(self, k):
        """:meth:`_build`, cached (an unreachable point is cached as None)."""
        if k in self.commands:
            return self.commands[k]
        self.commands[k] = c = self._build(k)
        if c is None:
            self.cache[k] = None
        return c

    def compute(self, k) -> tuple[str, Point | None]:
        """``("ok", point)``, ``("unreachable", None)`` or ``("failed", None)`` (it raised: :meth:`evaluate` computes
        it again and raises, or handles it, where it would have) of the normalised point ``k``, from nothing: no cache
        read or written."""
        try:
            c = self._build(k)
            return ("unreachable", None) if c is None else ("ok", self._point(k, self.model.evaluate(c)))
        except Exception:  # noqa: BLE001 - recomputed where the search needs it
            return ("failed", None)

    def prefetch(self, us) -> None:
        """Compute the new points of ``us`` across the worker processes and this one (see the class docstring)."""
        if self._pool is None:
            return
        new = [k for k in dict.fromkeys(self.key(u) for u in us) if k not in self.cache and k not in self.ready and k not in self.commands]
        n = min(self.workers, len(new))
        if n < 2:
            return
        parts = [new[i::n] for i in range(n)]
        jobs = [self._pool.apply_async(_forked_points, (part,)) for part in parts[1:]]
        done = _forked_points_here(self, parts[0])
        for job in jobs:
            done += job.get()
        for k, (status, p) in done:
            if status != "failed":
                self.ready[k] = p

    @contextmanager
    def parallel(self):
        """The worker processes of :meth:`prefetch`, forked from this one (which holds the models and caches) for the
        duration of the block; none with one worker."""
        global _FORKED
        if self.workers < 2:
            yield self
            return
        import multiprocessing

        _FORKED = self
        try:
            pool = multiprocessing.get_context("fork").Pool(self.workers - 1)
        finally:
            _FORKED = None  # the children have their copy
        self._pool = pool
        try:
            yield self
        finally:
            self._pool = None
            pool.terminate()
            pool.join()

    def evaluate(self, us) -> list[Point | None]:
        """Points of the normalised ``us``, new ones in one batch; None where IK cannot reach a waypoint."""
        keys = [self.key(u) for u in us]
        self.last = list(keys)
        todo, commands, ready = [], [], {}
        for k in dict.fromkeys(keys):
            if k in self.cache:
                continue
            if k in self.ready:
                p = self.ready.pop(k)
                if p is None:
                    self.cache[k] = self.commands[k] = None
                else:
                    todo.append(k)
                    ready[k] = p
                continue
            c = self._command(k)
            if c is not None:
                commands.append(c)
                todo.append(k)
        records = iter(self._records(commands))
        for k in todo:
            self.cache[k] = p = ready[k] if k in ready else self._point(k, next(records))
            self.order.append(p)
            self._note_best(p)
            self.commands.pop(k, None)
        return [self.cache[k] for k in keys]

    def _note_best(self, p: Point) -> None:
        for i, counts in enumerate((p.feasible, True)):
            if counts and (self._best[i] is None or p.cost_C < self._best[i].cost_C):
                self._best[i] = p

    def best(self) -> Point:
        """:func:`~plir_twin.optimise.guard.best_point` of :attr:`order` (the first cheapest feasible point, else the
        first cheapest point), kept as the points arrive instead of searched for again each generation."""
        if not self.order:
            raise ValueError("no point evaluated yet")
        return self._best[0] if self._best[0] is not None else self._best[1]

    def _records(self, commands) -> list[TrajectoryRecord | None]:
        if not commands:
            return []
        try:
            return self.model.evaluate_batch(commands)
        except SimulationError:  # one rollout went unstable: the others one at a time, the unstable ones infeasible
            out = []
            for c in commands:
                try:
                    out.append(self.model.evaluate(c))
                except SimulationError:
                    out.append(None)
            return out

    def _point(self, k, rec) -> Point:
        if rec is None:
            return Point(list(k), math.inf, None, {}, ["the closed loop went unstable"])  # type: ignore[arg-type]
        measured = self.constraint.measure(rec)
        return Point(list(k), cost(rec, "ito") + self.constraint.penalty_C(measured), rec, measured, self.constraint.problems(rec, measured))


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
    seed: int = 0
    population: int = 0
    search: str = "cma"
    restarts: int = RESTARTS
    box_m: float = BOX_M
    bounds: dict = field(default_factory=dict)
    clearance_required_m: float | None = None
    start_x: list[float] = field(default_factory=list)
    ito: dict | None = None  # the guarded ITO run it started from (after_ito), as optimiser.ito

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
            "method": self.method, "model": self.model, "search": self.search, "seed": self.seed, "population": self.population,
            "restarts": self.restarts,
            "x": self.x, "cost_C": self.cost_C, "start_cost_C": self.start.cost_C, "evaluations": self.evaluations,
            "iterations": self.generations, "generations": self.generations,
            "baseline_charge_C": self.baseline_charge_C, "baseline_duration_s": self.baseline.duration_s,
            "baseline_interval_times_s": self.baseline.interval_times_s.tolist(), "charge_reduction": self.reduction,
            "success": self.success, "reason": self.reason, "message": self.message,
            "start": {"x": self.start_x, "cost_C": self.start.cost_C, "feasible": self.start.feasible, "note": self.start_note},
            "start_waypoints": np.asarray(self.start_waypoints).tolist(), "waypoint_displacements_m": self.displacements_m(),
            "waypoint_box_m": self.box_m, "bounds": self.bounds, "clearance_required_m": self.clearance_required_m,
            "wall_s": self.wall_s, "history": [g.__dict__ for g in self.history], "trace": self.trace,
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
             start_times=None, sigma0: float | None = None, search: str = "cma", stall_generations: int = STALL_GENERATIONS,
             restarts: int = RESTARTS, progress: Progress | None = None, workers: int | None = None) -> SpacetimeResult:
    """Minimise J^P over the intermediate waypoints and the interval times with the clearance constraint (module
    docstring). ``start_times``: the interval times to start from with the scenario's waypoints (ITO's result);
    ``stall_generations``: the stagnation window that counts as converged; ``workers``: processes computing a
    generation's points (default :func:`default_workers`; the result is the same with any number)."""
    t0 = time.perf_counter()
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
    check_clearance_reachable(scenario, ev.params, constraint.required_m)
    if workers is not None and workers < 1:
        raise ScenarioError(f"workers must be >= 1, got {workers}")
    batch = Batch(sp, ev, constraint, default_workers(ev) if workers is None else workers)
    baseline_cmd = solve(scenario, ev.params).command
    start, start_note = _start(batch, sp, scenario, baseline_cmd.interval_times_s, start_times)
    with batch.parallel(), task(progress, max_generations, f"spacetime ({search}, population {pop})") as bar:
        if search == "cma":
            history, converged, message = _cma(batch, np.array(start.x), seed, pop, steps(sp, sigma0), max_generations, bar,
                                               stall_generations, restarts)
        else:
            history, converged, message = _de(batch, np.array(start.x), seed, pop, max_generations, bar, stall_generations)
            pop = max(1, math.ceil(pop / sp.dim)) * sp.dim  # scipy's population: a multiple of the dimension
        best, pushed = _settle(batch, sp)
    success, reason = guard(start, best, start_note=start_note, pushed=pushed, converged=converged, search_note=message)
    baseline = ev.evaluate(baseline_cmd)
    trace = [{"x": sp.physical(p.x), "cost_C": p.cost_C, "charge_C": p.record.charge_C, "feasible": p.feasible, "breaks": breaks(p, constraint),
              "limit_ratio": p.record.limit_ratio} for p in batch.order if p.record is not None]
    return SpacetimeResult(
        method="spacetime", model=ev.name, record=best.record, x=sp.physical(best.x), cost_C=float(best.cost_C),
        evaluations=len(batch.order), generations=len(history), baseline=baseline, start=start, start_note=start_note,
        start_waypoints=np.asarray(scenario.waypoints, float).tolist(), best=best, success=success, reason=reason, message=message,
        history=history, trace=trace, wall_s=time.perf_counter() - t0, seed=seed, population=pop, search=search, restarts=restarts, box_m=box_m,
        bounds={"low": sp.physical(np.zeros(sp.dim)), "high": sp.physical(np.ones(sp.dim))},
        clearance_required_m=constraint.required_m if scenario.obstacles else None, start_x=sp.physical(start.x),
    )


def ito_json(ito) -> dict:
    """What a spacetime result says of the ITO run it started from."""
    return {"x": ito.x, "cost_C": ito.cost_C, "charge_C": ito.record.charge_C, "success": ito.success, "reason": ito.reason,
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
