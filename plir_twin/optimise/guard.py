"""Guardrails every optimiser shares: the clearance constraint, a feasible start, and the final verdict.

:class:`Constraint` makes ``[avoidance] clearance`` (m) a continuous penalty in C (``K_CLEARANCE_C_PER_M`` per metre
short) on the commanded and, on the closed loop, the simulated path; :class:`Point` is one evaluated point;
:func:`pick_start` the first feasible start; :func:`best_point` the best feasible point; :func:`guard` the verdict
``(success, reason)``, which also refuses a closed-loop result the robot lags behind (:func:`lag_problem`). TRO, ITO
(Chapter 4) and spacetime use the same pieces, and the command line exits 3 with
``reason`` when ``success`` is false. Detail: docs/optimisation.md#guardrails-optimiseguardpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from plir_twin.plan.clearance import PathClearance, checker_for
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.evaluator import Evaluator, IDModelEvaluator, twin_of
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import LAG_TOL_M, settle_of

#: Penalty per metre of shortfall (C/m): 1 mm short of the clearance costs 1 C, about half a manoeuvre's charge,
#: steep enough that a minimum of the penalised cost keeps the clearance, and continuous, so that the simplex sees a
#: slope where the distance changes (the limits' penalties of eq. 4.3 are 160 C per unit of 1/lambda - 1).
K_CLEARANCE_C_PER_M = 1000.0
#: A limit ratio above 1 + LIMIT_TOL counts as broken.
LIMIT_TOL = 1e-9


def broken_limits(record: TrajectoryRecord) -> list[str]:
    """The limits (torque, speed, current) a record breaks."""
    return [k for k in LIMITS if record.limit_ratio.get(k, 0.0) > 1.0 + LIMIT_TOL]


class Constraint:
    """The clearance constraint of one scenario on one evaluator (see the module docstring). ``required_m``:
    the clearance asked of the boxes (default the scenario's ``[avoidance] clearance``)."""

    def __init__(self, scenario, model: Evaluator, required_m: float | None = None):
        self.required_m = float(scenario.avoidance.clearance if required_m is None else required_m)
        twin = twin_of(model, scenario.gripper)
        self.checker = checker_for(scenario, twin)
        self.closed_loop = bool(model.closed_loop)
        self._id = IDModelEvaluator(getattr(model, "twins", model.params)) if model.closed_loop else None

    def commanded(self, record: TrajectoryRecord) -> TrajectoryRecord:
        """The commanded path of a record: itself for the ID model, the ID model of its command for the closed loop."""
        return record if self._id is None or record.model == "id" else self._id.evaluate(record.command)

    def measure(self, record: TrajectoryRecord) -> dict[str, PathClearance]:
        """``commanded`` and (closed loop) ``simulated`` clearances, both on the record's clock."""
        cmd = self.commanded(record)
        out = {"commanded": self.checker.path(cmd).shifted(record.trajectory_start_s - cmd.trajectory_start_s)}
        if record is not cmd:
            out["simulated"] = self.checker.path(record)
        return out

    def measure_many(self, records, windows: int = 0, cap_m: float = np.inf) -> list[dict[str, PathClearance]] | tuple[list, np.ndarray]:
        """:meth:`measure` of each record, the same numbers: ID-model records (their own commanded path) in one
        :meth:`~plir_twin.plan.clearance.ClearanceChecker.paths` call, the others one by one. ``windows`` >= 1 (ID-model
        records only): also the commanded path's minimum distance to the boxes in each of that many parts,
        ``(measured, (records, windows) m)``, a part not measured (no pair's bound below ``cap_m``) ``inf``
        (:meth:`~plir_twin.plan.clearance.ClearanceChecker.paths_windows`)."""
        records = list(records)
        own = [i for i, r in enumerate(records) if self.commanded(r) is r]
        if windows and len(own) < len(records):
            raise ValueError("clearance windows: ID-model records only")
        got, W = self.checker.paths_windows([records[i] for i in own], windows, cap_m)
        out: list = [None] * len(records)
        for i, c in zip(own, got):
            out[i] = {"commanded": c.shifted(0.0)}
        measured = [m if m is not None else self.measure(r) for m, r in zip(out, records)]
        return (measured, W) if windows else measured

    def penalty_C(self, measured: dict[str, PathClearance]) -> float:
        return K_CLEARANCE_C_PER_M * sum(c.shortfall(self.required_m) for c in measured.values())

    def problems(self, record: TrajectoryRecord, measured: dict[str, PathClearance]) -> list[str]:
        """What a point breaks, in words: its limits, then each path's clearance."""
        out = [f"{k} limit broken (ratio {record.limit_ratio[k]:.3f})" for k in broken_limits(record)]
        for path, c in measured.items():
            out += c.problems(self.required_m, path)
        robust = record.extra.get("robust")  # a RobustEvaluator's record: the clearance is required on every sample
        if robust and robust["violating_samples"]:
            out.append(f"{robust['violating_samples']} of {robust['samples']} perturbed twins collide, go unstable or come closer "
                       f"than the clearance")
        return out


def lag_problem(record: TrajectoryRecord) -> str:
    """Why a closed-loop result is not acceptable for its lag, or "": the detached gripper's centre farther than
    :data:`plir_twin.sim.settle.LAG_TOL_M` from the final waypoint at the end of the command's window (``closed_loop.settle``;
    issue 28, item 5). Whatever the objective; the ID model follows its command exactly (no lag)."""
    settle = settle_of(record)  # {}: an ID-model record (or a point without one)
    if not settle or settle["lag_m"] <= LAG_TOL_M:
        return ""
    return (f"the gripper lags {settle['lag_m'] * 1000:.1f} mm behind the final waypoint at the end of the command "
            f"(tolerance {LAG_TOL_M * 1000:g} mm): the robot cannot follow the command")


@dataclass
class Point:
    """One evaluated point of an optimiser."""

    x: list[float]
    cost_C: float  # what the optimiser minimised: J or J^P plus the clearance penalty
    record: TrajectoryRecord
    clearance: dict = field(default_factory=dict)  # path -> PathClearance
    problems: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.problems

    def clearance_json(self) -> dict:
        return {k: c.as_dict() for k, c in self.clearance.items()}


def pick_start(candidates: Sequence, evaluate: Callable[[object], Point]) -> tuple[Point, str]:
    """The first feasible candidate start and "" , else the least costly candidate and why none was feasible."""
    points = []
    for x in candidates:
        p = evaluate(x)
        if p.feasible:
            return p, ""
        points.append(p)
    best = min(points, key=lambda p: p.cost_C)
    return best, f"no feasible start found ({len(points)} tried; the best: {'; '.join(best.problems)})"


def best_point(points: Sequence[Point]) -> Point:
    """The best feasible point (lowest cost), else the best point."""
    feasible = [p for p in points if p.feasible]
    return min(feasible or points, key=lambda p: p.cost_C)


def at_bounds(x, lo, hi, tol: float = 1e-9) -> list[tuple[int, float, int]]:
    """(index, bound, inward direction) of every variable on a bound."""
    out = []
    for i, v in enumerate(np.asarray(x, float)):
        lo_i, hi_i = np.broadcast_to(lo, len(x))[i], np.broadcast_to(hi, len(x))[i]
        if v <= lo_i + tol * max(1.0, abs(lo_i)):
            out.append((i, float(lo_i), +1))
        elif v >= hi_i - tol * max(1.0, abs(hi_i)):
            out.append((i, float(hi_i), -1))
    return out


def guard(start: Point, best: Point, *, start_note: str = "", pushed: Sequence[str] = (), converged: bool = True,
          search_note: str = "") -> tuple[bool, str]:
    """``(success, reason)`` of an optimiser's result (see the module docstring; a closed-loop result the robot lags
    behind, :func:`lag_problem`, is not successful). ``start_note``: why the start is
    not feasible ("" when it is); ``pushed``: the bounds the result sits on while the cost still falls towards them,
    in words; ``converged``/``search_note``: whether the search stopped on its tolerances, and its own message."""
    reasons = list(best.problems)
    if not best.feasible and start_note:
        reasons.insert(0, start_note)
    reasons += [f"{b}: a bound reached" for b in pushed]
    reasons += [lag] if (lag := lag_problem(best.record)) else []
    if best.cost_C > start.cost_C + 1e-12:
        reasons.append(f"the cost {best.cost_C:.4f} C is worse than the start's {start.cost_C:.4f} C")
    if not converged:
        reasons.append(f"the search did not converge ({search_note})" if search_note else "the search did not converge")
    return not reasons, "; ".join(reasons)
