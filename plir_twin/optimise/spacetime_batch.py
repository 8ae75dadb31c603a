"""The cost of spacetime's points, a generation at a time (:class:`Batch`), split out of :mod:`plir_twin.optimise.spacetime`.

A point is normalised decision variables (:class:`plir_twin.optimise.spacetime.Space`): its command (IK of the
intermediate waypoints, the spline), its record on the evaluator (a whole generation in one
:meth:`~plir_twin.sim.evaluator.Evaluator.evaluate_batch` call: one ``mujoco.batch`` on the closed loop, one vectorised
Newton-Euler pass on the ID model, :mod:`plir_twin.sim.batch_dynamics`) and the clearance constraint
(:class:`plir_twin.optimise.guard.Constraint`). Optionally computed in forked worker processes (:meth:`Batch.prefetch`).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from plir_twin.exceptions import ReachabilityError, SimulationError
from plir_twin.optimise.guard import Constraint, Point
from plir_twin.sim.evaluator import Evaluator, cost_on, twin_of
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import command_at, id_model, waypoint_angles

if TYPE_CHECKING:
    from plir_twin.optimise.spacetime import Space

#: SLSQP's clearance constraints in units of this (m): a centimetre short weighs as the whole of a limit
CLEARANCE_SCALE_M = 0.01
#: A clearance part farther than the required clearance + this (m) counts as that far (its constraint slack and flat:
#: a part away from the box, whose nearest pair switches as the path moves, adds no slope), as does the line
PART_CAP_M = 0.003

#: The batch a forked worker process computes points of (set in the parent just before the fork, :meth:`Batch.parallel`).
_FORKED: "Batch | None" = None


def _forked_points(keys) -> list:
    """In a worker process: ``(key, (status, point))`` of each key (:meth:`Batch.compute`)."""
    return [(k, _FORKED.compute(k) if _FORKED is not None else ("failed", None)) for k in keys]


def _forked_points_here(batch: "Batch", keys) -> list:
    """This process's share of a prefetch: as :func:`_forked_points`."""
    return [(k, batch.compute(k)) for k in keys]


class Batch:
    """The cost of normalised points, a generation at a time (cached: a point is evaluated once).

    With ``workers`` > 1 (the ID model, :func:`default_workers`), :meth:`prefetch` computes a generation's new points
    in forked worker processes (and this one) before the search looks at them, each point exactly as
    :meth:`evaluate` computes it (IK, command, :meth:`~plir_twin.sim.evaluator.Evaluator.evaluate_batch`, the clearance
    constraint): a pure function of the point, so the results, their order and the evaluation count are the same
    with any number of workers; only the wall time changes."""

    def __init__(self, sp: Space, model: Evaluator, constraint: Constraint, workers: int = 1, windows: int = 0):
        self.space, self.model, self.constraint = sp, model, constraint
        self.params = model.params
        self.twin = twin_of(model, sp.scenario.gripper)
        self.kin = id_model(self.twin).kin
        self.q_start = waypoint_angles(self.kin, sp.scenario.waypoints, sp.scenario.source)  # raises if the start is out of reach
        self.cache: dict[tuple, Point | None] = {}
        self.commands: dict[tuple, object] = {}
        self.order: list[Point] = []
        self._best: list[Point | None] = [None, None]  # the first cheapest point of order, feasible ones and all (best())
        self.last: list = []  # the normalised points of the last evaluate() call
        self.workers = max(1, int(workers))
        self.ready: dict[tuple, Point | None] = {}  # prefetched points (None: IK cannot reach), not yet taken by evaluate()
        self._pool = None
        #: with ``windows`` >= 1 (the ID model): each point's commanded-path minimum distance to the boxes in that many
        #: parts (m, :meth:`plir_twin.optimise.guard.Constraint.measure_many`), by key, for :meth:`constraints`
        self.n_windows = int(windows)
        self.windows: dict[tuple, np.ndarray] = {}
        self._limits = id_model(self.twin).limits
        self._ik_cache: dict[tuple, np.ndarray | None] = {}  # (waypoint index, x, y, z): its joint angles (:meth:`_ik`)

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
        for i in range(1, len(w) - 1):
            q_i = self._ik(i, w[i])
            if q_i is None:
                return None
            q[i] = q_i
        sc = replace(self.space.scenario, waypoints=w, interval_times=tuple(map(float, r)))
        return command_at(sc, r, self.twin, q)

    def _ik(self, i: int, target) -> np.ndarray | None:
        """IK of intermediate waypoint ``i`` at ``target`` (3,) m from the start's solution there, None where it cannot
        reach; cached by the exact target (a pure function of it): a finite-difference batch moves one coordinate of one
        waypoint per point, so the other waypoints' solutions, and every one of a time step's, are the base point's."""
        key = (i, *map(float, target))
        if key not in self._ik_cache:
            try:
                self._ik_cache[key] = self.kin.ik(target, start=self.q_start[i]).q
            except ReachabilityError:
                self._ik_cache[key] = None
        return self._ik_cache[key]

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
            return ("unreachable", None) if c is None else ("ok", self._point(k, self.model.evaluate_batch([c])[0]))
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
        records = self._records(commands)
        new = [k for k in todo if k not in ready]
        if self.n_windows:
            ms, W = self.constraint.measure_many([r for r in records if r is not None], self.n_windows, self.constraint.required_m + PART_CAP_M)
            self.windows.update(zip([k for k, r in zip(new, records) if r is not None], W))
        else:
            ms = self.constraint.measure_many([r for r in records if r is not None])
        measured = iter(ms)
        points = iter([self._point(k, r, None if r is None else next(measured)) for k, r in zip(new, records)])
        for k in todo:
            self.cache[k] = p = ready[k] if k in ready else next(points)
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

    def _point(self, k, rec, measured=None) -> Point:
        """The point ``k`` of record ``rec`` (None: unstable), its clearances ``measured`` (default: measured here)."""
        if rec is None:
            return Point(list(k), math.inf, None, {}, ["the closed loop went unstable"])  # type: ignore[arg-type]
        if measured is None:
            measured = self.constraint.measure(rec)
        return Point(list(k), cost_on(self.model, rec, "ito") + self.constraint.penalty_C(measured), rec, measured, self.constraint.problems(rec, measured))

    def constraints(self, p: Point) -> tuple[float, np.ndarray]:
        """SLSQP's objective and constraints at an ID-model point (:func:`plir_twin.optimise.spacetime.optimise`,
        ``search="slsqp"``): ``(J (C, eq. 2.33), g)``, feasible where every g >= 0: per joint 1 - peak |tau| / tau_max
        (eq. 2.19) and 1 - peak (r k_phi |omega| + I R) / V_max (eq. 2.21's speed limit as the voltage it needs: <= 1
        exactly where the speed ratio is, and continuous where the ratio jumps to its stall cap), 1 - peak battery
        current / its limit (eq. 2.31), then each clearance part's (distance - required) / 1 cm and the line's distance
        / 1 cm (the commanded path, :attr:`windows`; at most :data:`PART_CAP_M` / 1 cm). On the feasible set J is J^P (eq. 4.3: no penalty)."""
        r, lim = p.record, self._limits
        torque = np.abs(r.tau).max(axis=0) / lim.torque_Nm
        volt = ((lim.gear * lim.motor_constant * np.abs(r.theta_dot) + r.current * lim.resistance) / lim.supply_voltage).max(axis=0)
        current = float(r.battery_current.max()) / lim.peak_current_A
        line = p.clearance["commanded"].line.distance_m
        parts = np.minimum(self.windows[self.key(p.x)] - self.constraint.required_m, PART_CAP_M)
        g = np.concatenate([1.0 - torque, 1.0 - volt, [1.0 - current], parts / CLEARANCE_SCALE_M,
                            [min(PART_CAP_M, math.inf if line is None else line) / CLEARANCE_SCALE_M]])
        return float(r.charge_C), g

    def confirmed(self, p: Point) -> Point:
        """``p`` with its clearances measured again by :meth:`plir_twin.optimise.guard.Constraint.measure`
        (:meth:`~plir_twin.plan.clearance.ClearanceChecker.path`: every frame's poses from ``mj_kinematics``, not the
        batch's array poses and bounds), its cost and problems with them: the exact check of a search's final result."""
        if p.record is None:
            return p
        return self._point(self.key(p.x), p.record, self.constraint.measure(p.record))
