"""Recalling a manoeuvre for an obstacle instance from the library (issue 29, item 4: ``plir library query``).

A robot meeting hardware of a known class (a scenario's ``[instance]``) recalls a stored manoeuvre instead of planning
and optimising one (Chapter 3's introduction, Section 4.4). :class:`Querier` answers the automatic pass of every
gripper the class names, front then rear (the rear in the rear frame at the front answer's final z): the nearest
entry in the class's normalised dimension space (:func:`nearest`; of entries as near, the first acceptable) as stored
where its commanded and stored simulated paths keep the clearance and no limit is broken; else the neighbours
interpolated (:func:`interpolate`), a short guarded ITO on the ID model with capped limit ratios
(:class:`CappedIDModel`, at most :data:`REFINE_EVALUATIONS` evaluations), a closed-loop rollout that picks the answer
(slowing it where it breaks only the closed loop's limits) and the answer played to its entry's perturbed twins
(``verify_s``, not in ``query_s``); where that answer is not acceptable, the nearest acceptable stored entry, then both
passes from one grid point. A marked entry is never an acceptable answer. ``query_s`` is wall time on Twins compiled
and entries read as the library is opened; ``computing_charge_C`` = I_C x ``query_s``. The steps, the JSON and what was measured:
docs/manoeuvre-library.md#querying-plir-library-query.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from scipy.optimize import minimize

from plir_twin.exceptions import LibraryError, ScenarioError
from plir_twin.library.classes import ObstacleClass, get, load_classes
from plir_twin.library.compute import stored_converged
from plir_twin.library.store import Entry, Library
from plir_twin.model.twin import Twins
from plir_twin.optimise.guard import Constraint, best_point, broken_limits
from plir_twin.optimise.intervals import ITO_BOUNDS, Objective
from plir_twin.optimise.online import STEP
from plir_twin.params import Params
from plir_twin.plan.avoid import rear_frame_boxes
from plir_twin.plan.clearance import ClearanceChecker, checker_for, record_qpos
from plir_twin.resources import data_path
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.dynamics import LIMITS, id_model, penalised_charge
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import settle_of
from plir_twin.sim.solver import command_at
from plir_twin.trajectory.command import Command

#: Inverse-distance weights 1 / d^p of the interpolation (step 3): p = 1 is linear interpolation between two entries.
IDW_POWER = 1.0
#: At most this many ID-model evaluations in the refinement (step 4; the start and the simplex included).
REFINE_EVALUATIONS = 12
#: The rear entry's first waypoint must lie this close (m) to where the front answer leaves the rear gripper.
START_TOL_M = 1e-3
#: A verified candidate that breaks only the closed loop's limits is slowed down at most this many times, each time
#: by its largest broken ratio and this margin (step 5).
SLOW_STEPS = 2
SLOW_MARGIN = 0.01
#: Entries whose normalised distance to the instance is within this of the nearest's are as near (step 1: a midway
#: instance's neighbours differ in the distance's last bits only).
TIE_TOL = 1e-9
#: The stored ensemble figures a query reports (store.py's ``ensemble`` block of an entry's metrics).
ENSEMBLE_KEYS = ("samples", "seed", "p_limit", "p_collision", "p_clearance_below", "charge_p95_C", "unstable")


class CappedIDModel(IDModelEvaluator):
    """The ID model with every limit ratio read against ``caps`` (ratio / cap: "broken" above 1 means above the cap)
    and J^P (eq. 4.3) recomputed on those ratios: the refinement's model (module docstring, step 4). ``caps``:
    {torque, speed, current} in (0, 1]."""

    name = "id"

    def __init__(self, twins: Twins, caps: dict[str, float]):
        super().__init__(twins)
        self.caps = {k: float(max(caps[k], 1e-6)) for k in LIMITS}
        self._raw: dict[tuple, TrajectoryRecord] = {}  # the uncapped record of every command evaluated (the ID model is deterministic)

    @staticmethod
    def _key(command) -> tuple:
        return (command.gripper, np.asarray(command.interval_times_s, float).tobytes(), np.asarray(command.waypoint_q, float).tobytes())

    def raw(self, command) -> TrajectoryRecord:
        """The uncapped ID-model record of ``command`` (its true ratios): evaluated once, then kept."""
        key = self._key(command)
        if key not in self._raw:
            self._raw[key] = super().evaluate(command)
        return self._raw[key]

    def set_caps(self, ratios: dict[str, float], closed_loop: dict[str, float] | None = None) -> None:
        """Cap each limit at the ID-model ratio where the closed loop would reach it: ``ratios`` (a start's on the ID model)
        over ``closed_loop`` (the closed loop's estimated ratios of that start), as if the two scaled together. The closed
        loop's limits are the robot's (the stored entries keep them), not the ID model's: a cap may exceed 1. Without a
        closed-loop estimate a limit is capped at the start's own ratio, at most 1."""
        cl = closed_loop or {}
        cap = lambda k: ratios[k] / cl[k] if cl.get(k, 0.0) > 0 else min(ratios[k], 1.0)  # noqa: E731
        self.caps = {k: float(max(cap(k), 1e-6)) for k in LIMITS}

    def _capped(self, rec: TrajectoryRecord) -> TrajectoryRecord:
        ratio = {k: rec.limit_ratio[k] / self.caps[k] for k in LIMITS}
        jp, pen = penalised_charge(rec.charge_C, ratio)
        return replace(rec, limit_ratio=ratio, charge_penalised_C=jp, penalties_C=pen)

    def evaluate(self, command) -> TrajectoryRecord:
        return self._capped(self.raw(command))

    def evaluate_batch(self, commands) -> list[TrajectoryRecord]:
        return [self._capped(r) for r in super().evaluate_batch(commands)]


@dataclass
class StoredPath:
    """A stored simulated path as the clearance checker reads a record: full-model ``qpos`` frames (in ``signals``),
    their times (s, lead-in hold included) and the detached gripper's centre (K, 3), m."""

    time_s: np.ndarray
    signals: dict
    ee_path: np.ndarray
    trajectory_start_s: float


@dataclass
class Pass:
    """One gripper's answer (module docstring). Charges in C, times in s, distances in the normalised dimension space."""

    gripper: str
    entry: Entry
    distance: float
    scenario: Scenario  # the answer's waypoints, the instance's boxes in this gripper's frame, the class's clearance
    command: object  # the answer's Command
    id_record: TrajectoryRecord  # its ID-model record (true ratios)
    interpolated: bool = False
    refined: bool = False
    neighbours: list = field(default_factory=list)  # [{"id", "distance", "weight"}] of the interpolation
    refinement: dict | None = None
    sim_record: TrajectoryRecord | None = None  # the verifying rollout (refined answers)
    answer_ensemble: dict | None = None  # the answer's own figures on its entry's perturbed twins (step 6; not stored answers)
    clearance: dict = field(default_factory=dict)  # "commanded", "simulated" -> PathClearance JSON
    closed_loop_limit_ratio: dict = field(default_factory=dict)
    charge_C: float | None = None  # closed loop: stored (unrefined) or the rollout's
    problems: list[str] = field(default_factory=list)
    note: str = ""
    query_s: float = 0.0
    verify_s: float = 0.0

    @property
    def success(self) -> bool:
        return not self.problems

    def _settled(self) -> dict:
        """The settled charge and the lag at the window's end (sim/settle.py) of the answer on the closed loop: the
        verifying rollout's, else the entry's stored ones (entries built before they were stored: None)."""
        s = settle_of(self.sim_record) if self.sim_record is not None else (self.entry.metrics.get("settle") or {})
        return {"settled_charge_C": s.get("charge_C"), "lag_m": s.get("lag_m")}

    def summary(self) -> dict:
        e = self.entry
        ens = e.metrics.get("ensemble", {})
        return {
            "gripper": self.gripper,
            "entry": {"id": e.id, "class": e.cls, "dimensions": dict(e.dimensions), "status": e.status, "marks": list(e.marks)},
            "distance": self.distance, "interpolated": self.interpolated, "refined": self.refined, "neighbours": self.neighbours,
            "waypoints": np.asarray(self.command.waypoints).tolist(), "interval_times_s": self.command.interval_times_s.tolist(),
            "duration_s": self.command.duration_s, "refinement": self.refinement,
            "clearance": self.clearance, "clearance_required_m": self.scenario.avoidance.clearance,
            "simulated_path": "rollout" if self.sim_record is not None else "stored",
            "limit_ratio": {"id": dict(self.id_record.limit_ratio), "closed_loop": dict(self.closed_loop_limit_ratio)},
            "charge_id_C": self.id_record.charge_C, "charge_C": self.charge_C,
            "stored_charge_C": e.metrics.get("charge_C"), "baseline_charge_C": e.metrics.get("baseline_charge_C"), **self._settled(),
            "ensemble": {"entry": e.id, **{k: ens.get(k) for k in ENSEMBLE_KEYS}}, "answer_ensemble": self.answer_ensemble,
            "robust_converged": stored_converged(e.metrics),
            "query_s": self.query_s, "verify_s": self.verify_s,
            "success": self.success, "reason": "; ".join(self.problems), "note": self.note,
        }


@dataclass
class QueryResult:
    """Every pass of one query (front, then rear), with the instance it answered."""

    library: str
    cls: ObstacleClass
    dimensions: dict
    passes: list[Pass]
    component_current_A: float
    query_s: float = 0.0  # steps 1-4, 7 and 8 of every pass, the instance's checks included (module docstring)
    neighbours_tried: int = 0  # passes that tried the neighbours (steps 3-5), whatever answered them in the end

    @property
    def verify_s(self) -> float:
        return float(sum(p.verify_s for p in self.passes))

    @property
    def computing_charge_C(self) -> float:
        return self.component_current_A * self.query_s

    @property
    def success(self) -> bool:
        return all(p.success for p in self.passes)

    @property
    def reason(self) -> str:
        return "; ".join(f"{p.gripper}: {'; '.join(p.problems)}" for p in self.passes if p.problems)

    def summary(self) -> dict:
        """The JSON of ``plir library query`` (module docstring); the per-pass keys in ``passes``."""
        return {"library": self.library, "class": self.cls.key, "instance": dict(self.dimensions),
                "refined": any(p.refined for p in self.passes), "interpolated": any(p.interpolated for p in self.passes),
                "neighbours_tried": self.neighbours_tried,
                "query_s": self.query_s, "verify_s": self.verify_s, "query_s_includes_verify": False,
                "computing_charge_C": self.computing_charge_C, "component_current_A": self.component_current_A,
                "success": self.success, "reason": self.reason, "passes": [p.summary() for p in self.passes]}


class Querier:
    """One library answering instances on one parameter set: its Twins built and compiled once (the ID model, the
    closed loop's model of both configurations) and reused by every query and check."""

    def __init__(self, library: Library, params: Params | Twins | None = None, options: Options | None = None):
        self.library = library
        self.classes = load_classes()  # read once: every query's class comes from here
        self.twins = params if isinstance(params, Twins) else Twins(params)
        self.params = self.twins.params
        self.ev = IDModelEvaluator(self.twins)
        self.options = options if options is not None else Options()
        # per entry id, made as the library is opened (they depend on the entry alone, not on the instance): its NPZ's
        # (Command, sim_qpos, time_s), its command's ID-model record, its stored simulated path as the clearance checker
        # reads it and the robot's poses along both paths (``open_s``: the time that took, not in any query's)
        self._stored: dict[str, tuple] = {}
        self._id_records: dict[str, TrajectoryRecord] = {}
        self._paths: dict[str, tuple[StoredPath, list]] = {}
        self._distribution = None  # the library's distribution, read on the first answer that step 6 checks
        t0 = time.perf_counter()
        for g in ("front", "rear"):  # compile what every query uses before any is timed
            twin = self.twins[g]
            twin.model()
            id_model(twin)
        bare = {g: ClearanceChecker((), self.twins[g]) for g in {e.gripper for e in library.entries}}  # the robot alone
        for e in library.entries:
            self._load(e, bare[e.gripper])
        self.open_s = time.perf_counter() - t0

    def query(self, scenario: Scenario) -> QueryResult:
        """The answer for ``scenario``'s [instance] (module docstring)."""
        t_start = time.perf_counter()
        self._seen: dict[tuple, tuple[Pass, list[str]]] = {}  # _as_stored's answers in this query
        self._tried = 0
        if scenario.instance is None:
            raise ScenarioError(f"{scenario.source}: no [instance] table (class = \"...\", dimensions = {{ ... }}): nothing to query")
        cls = get(scenario.instance["class"], classes=self.classes)
        dims = cls.check(scenario.instance["dimensions"])
        if not cls.passable:
            raise LibraryError(f"{scenario.source}: class {cls.key} is not passed along the line ({cls.reason}): the library holds no manoeuvre for it")
        boxes = tuple(cls.boxes(dims)) + tuple(scenario.obstacles)
        base = replace(cls.scenario(dims), obstacles=boxes, source=scenario.source, name=scenario.name or cls.name)
        passes: list[Pass] = []
        z_front = None
        for gripper in [g for g in ("front", "rear") if g in cls.grippers]:
            passes.append(self._answer(cls, dims, self._frame(base, gripper, z_front), None if gripper == "front" else z_front))
            if gripper == "front":
                z_front = float(np.asarray(passes[-1].command.waypoints)[-1][2])
        if len(passes) == 2 and not all(p.success for p in passes):
            t0 = time.perf_counter()
            pair = self._pair(cls, dims, base, passes)
            if pair is not None:
                passes = pair
            passes[-1].query_s += time.perf_counter() - t0
        result = QueryResult(str(self.library.path), cls, dims, passes, float(self.params["battery.component_current"]), neighbours_tried=self._tried)
        result.query_s = time.perf_counter() - t_start - result.verify_s
        return result

    @staticmethod
    def _frame(base: Scenario, gripper: str, z_front: float | None) -> Scenario:
        """The instance in ``gripper``'s own frame (the rear's turned about the front answer's final ``z_front``)."""
        own = base.obstacles if gripper == "front" else tuple(rear_frame_boxes(base.obstacles, z_front if z_front is not None else 0.0))
        return replace(base, gripper=gripper, obstacles=own, avoidance=replace(base.avoidance, mode="off"))

    def _answer(self, cls: ObstacleClass, dims: dict, sc: Scenario, z_start: float | None) -> Pass:
        """One gripper's pass: steps 1-6, then step 7 where their answer is not acceptable."""
        t0 = time.perf_counter()
        p, candidates = self._pass(cls, dims, sc, z_start)
        p.query_s = time.perf_counter() - t0
        if candidates:
            self._tried += 1
            self._verify(p, candidates)
            if p.success:
                self._chance(p)
        if not p.success:
            t1 = time.perf_counter()
            p = self._fallback(p, cls, dims, sc, z_start)
            p.query_s += time.perf_counter() - t1
        return p

    def _pair(self, cls: ObstacleClass, dims: dict, base: Scenario, passes: list[Pass]) -> list[Pass] | None:
        """Step 8: where a pass has no acceptable answer, both passes from one grid point's two entries as stored (the
        nearest point whose front and rear entries are both acceptable here, the rear starting where that front entry
        ends); None where no point's are."""
        rear = {tuple(sorted(e.dimensions.items())): e for e in self.library.entries_of(cls.key, "rear") if e.status == "ok"}
        why = "; ".join(f"{p.gripper}: {'; '.join(p.problems)}" for p in passes if p.problems)
        for d, ef in nearest(cls, dims, self.library.entries_of(cls.key, "front")):
            er = rear.get(tuple(sorted(ef.dimensions.items())))
            if ef.status != "ok" or er is None:
                continue
            pf, bad = self._as_stored(self._frame(base, "front", None), d, ef, None, exact=False)
            if bad:
                continue
            z = float(np.asarray(pf.command.waypoints)[-1][2])
            pr, bad = self._as_stored(self._frame(base, "rear", z), d, er, z, exact=False)
            if not bad:
                for p in (pf, pr):
                    p.note = f"entries {ef.id} and {er.id} as stored, the nearest grid point whose two entries are acceptable (the first answer was not: {why})"
                pf.query_s, pf.verify_s = passes[0].query_s, passes[0].verify_s
                pr.query_s, pr.verify_s = passes[1].query_s, passes[1].verify_s
                return [pf, pr]
        return None

    # ------------------------------------------------------------------ one pass
    def _pass(self, cls: ObstacleClass, dims: dict, sc: Scenario, z_start: float | None) -> tuple[Pass, list]:
        """Steps 1-4 of the module docstring for one gripper: the pass and the candidates to verify (none where the stored
        entry is the answer, or is marked); ``z_start``: the rear gripper's start (rear frame), None for the front."""
        entries = self.library.entries_of(cls.key, sc.gripper)
        if not entries:
            raise LibraryError(f"{self.library.path}: no {sc.gripper} entry of class {cls.key} (the library's classes: "
                               f"{', '.join(sorted({e.cls for e in self.library.entries})) or 'none'})")
        ranked = nearest(cls, dims, entries)
        tied = [de for de in ranked if de[0] <= ranked[0][0] + TIE_TOL][1:]
        p, problems = self._as_stored(sc, *ranked[0], z_start)
        other = self._first_acceptable(sc, tied, z_start) if problems or p.entry.status != "ok" else None
        if other is not None:  # an entry as near that is acceptable as stored
            other.note = f"entry {other.entry.id} as stored (as near as {p.entry.id}, which {'is marked' if p.entry.status != 'ok' else 'does not clear it'})"
            return other, []
        e0 = p.entry
        if e0.status != "ok":
            p.problems = [f"the nearest entry {e0.id} is marked ({'; '.join(e0.marks) or 'no reason given'}): a marked entry is never an acceptable answer"]
            return p, []
        if not problems:
            p.note = f"entry {e0.id} as stored"
            return p, []
        p.note = f"entry {e0.id} as stored is not acceptable here ({'; '.join(problems)})"
        return p, self._refine(p, ranked, z_start)

    def _fallback(self, p: Pass, cls: ObstacleClass, dims: dict, sc: Scenario, z_start: float | None) -> Pass:
        """Step 7: where the answer of steps 2-6 is not acceptable, the nearest entry that is (not marked, clearing the
        instance and keeping the limits as stored, as step 2 checks it), farther as it may be: a stored entry is checked
        on its perturbed twins, an interpolation is not. ``p`` itself where none is, with what it broke."""
        ranked = [(d, e) for d, e in nearest(cls, dims, self.library.entries_of(cls.key, sc.gripper)) if e.id != p.entry.id or p.sim_record is not None]
        other = self._first_acceptable(sc, ranked, z_start)
        if other is None:
            return p
        what = "answer from the neighbours" if p.sim_record is not None else f"entry {p.entry.id}"
        other.note = f"entry {other.entry.id} as stored, the nearest acceptable entry (the {what} was not acceptable: {'; '.join(p.problems)})"
        other.refinement, other.neighbours, other.verify_s, other.query_s = p.refinement, p.neighbours, p.verify_s, p.query_s
        if other.refinement is not None:
            other.refinement = {**other.refinement, "used": "stored (fallback)"}
        return other

    def _first_acceptable(self, sc: Scenario, ranked: list[tuple[float, Entry]], z_start: float | None) -> Pass | None:
        """The pass of the first unmarked entry of ``ranked`` that is acceptable as stored (step 2), else None."""
        for d, e in ranked:
            if e.status == "ok":
                p, problems = self._as_stored(sc, d, e, z_start, exact=False)
                if not problems:
                    return p
        return None

    def _as_stored(self, sc: Scenario, d: float, e: Entry, z_start: float | None, exact: bool = True) -> tuple[Pass, list[str]]:
        """Step 2 for one entry: the pass answering with ``e`` as stored and what it breaks here, in words (measured
        once per query for each entry, set of boxes and start: steps 7 and 8 ask again of entries step 2 saw).
        ``exact`` False: a path's clearance search stops at the first distance that refuses it (a refused pass's
        clearance is then not its least; an accepted one's always is): for the entries a scan passes over."""
        key = (e.id, sc.obstacles, z_start, d, exact)
        if key not in self._seen:
            self._seen[key] = self._stored_pass(sc, d, e, z_start, exact)
        p, problems = self._seen[key]
        return replace(p, problems=list(p.problems), neighbours=list(p.neighbours), clearance=dict(p.clearance)), list(problems)

    def _stored_pass(self, sc: Scenario, d: float, e: Entry, z_start: float | None, exact: bool) -> tuple[Pass, list[str]]:
        cmd = self.stored(e)[0]
        p = Pass(sc.gripper, e, d, replace(sc, waypoints=np.asarray(cmd.waypoints, float)), cmd, self.stored_id_record(e))
        p.closed_loop_limit_ratio = dict(e.metrics.get("limit_ratio", {}))
        p.charge_C = e.metrics.get("charge_C")
        p.clearance, problems = self._stored_clearance(p, e, exact)
        if z_start is not None and np.linalg.norm(np.asarray(cmd.waypoints)[0] - [0.0, 0.0, z_start]) > START_TOL_M:
            problems.append(f"entry {e.id} starts at z = {np.asarray(cmd.waypoints)[0][2]:.3f} m, the rear gripper is at {z_start:.3f} m")
        return p, problems

    def stored(self, entry: Entry) -> tuple[Command, np.ndarray, np.ndarray]:
        """:func:`stored` of ``entry``, read as the library was opened (a library's entries do not change while it is
        open: Library.open checked their files)."""
        return self._stored[entry.id]

    def stored_id_record(self, entry: Entry) -> TrajectoryRecord:
        """The ID-model record of ``entry``'s stored command, evaluated as the library was opened."""
        return self._id_records[entry.id]

    def _load(self, e: Entry, checker: ClearanceChecker) -> None:
        """What the queries read of entry ``e`` (``__init__``): its NPZ, its command's ID-model record, its stored
        simulated path and the robot's poses along both paths (on its gripper's model, ``checker``'s: the same for any
        boxes)."""
        cmd, q, t = self._stored[e.id] = stored(e)
        rec = self._id_records[e.id] = self.ev.evaluate(cmd)
        path = stored_path(e, q, t, checker, cmd, self.params)
        self._paths[e.id] = path, [checker.poses(record_qpos(checker.model, r)) for r in (rec, path)]

    def _stored_clearance(self, p: Pass, e: Entry, exact: bool = True) -> tuple[dict, list[str]]:
        """Both stored paths' clearance from the instance (JSON, commanded on the simulated clock) and what they and the
        limits break, in words (step 2; ``exact``: :meth:`_as_stored`)."""
        checker = checker_for(p.scenario, self.twins[p.gripper])
        path, poses = self._paths[e.id]
        req = p.scenario.avoidance.clearance
        stop = None if exact else req
        paths = {"commanded": checker.path(p.id_record, poses[0], stop).shifted(path.trajectory_start_s), "simulated": checker.path(path, poses[1], stop)}
        problems = [x for k, v in paths.items() for x in v.problems(req, k)]
        problems += [f"{k} limit broken on the stored closed loop (ratio {v:.3f})" for k, v in p.closed_loop_limit_ratio.items() if v > 1.0 + 1e-9]
        return {k: v.as_dict() for k, v in paths.items()}, problems

    def _refine(self, p: Pass, ranked: list[tuple[float, Entry]], z_start: float | None) -> list[tuple[str, TrajectoryRecord]]:
        """Steps 3 and 4: the candidates (label, ID-model record): the interpolated start, and the refined point where it
        is feasible on the capped ID model and costs less; ``p`` takes the start's scenario and the refinement's facts."""
        waypoints, times, used = interpolate(ranked, z_start, lambda e: self.stored(e)[0])
        p.interpolated, p.refined, p.neighbours = len(used) > 1, True, used
        sc = replace(p.scenario, waypoints=waypoints)
        capped = CappedIDModel(self.twins, dict.fromkeys(LIMITS, 1.0))
        obj = Objective(sc, "ito", capped, Constraint(sc, capped))
        lo, hi = ITO_BOUNDS
        x0 = np.clip(times, lo, hi)
        by_id = {e.id: e for _, e in ranked}
        closed = {k: sum(u["weight"] * by_id[u["id"]].metrics.get("limit_ratio", {}).get(k, 0.0) for u in used) for k in LIMITS}
        capped.set_caps(capped.raw(obj.command(x0)).limit_ratio, closed)
        start = obj.point(x0)
        simplex = np.vstack([x0] + [np.clip(x0 + STEP * x0[i] * e, lo, hi) for i, e in enumerate(np.eye(len(x0)))])
        minimize(obj, x0, method="Nelder-Mead", bounds=[(lo, hi)] * len(x0),
                 options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-3, "maxfev": max(1, REFINE_EVALUATIONS - 1)})
        best = best_point(obj.points())
        better = best.feasible and best.cost_C < start.cost_C - 1e-9
        p.scenario = sc
        p.refinement = {"evaluations": len(obj.trace), "start_interval_times_s": x0.tolist(), "start_cost_C": start.cost_C,
                        "best_cost_C": best.cost_C, "best_interval_times_s": best.record.interval_times_s.tolist(), "improved": better,
                        "estimated_closed_loop_ratio": closed, "caps": dict(capped.caps), "used": "start"}
        cands = [("start", start)] + ([("refined", best)] if better else [])
        return [(label, capped.raw(pt.record.command)) for label, pt in cands]  # their true ID-model ratios (kept, not recomputed)

    def _verify(self, p: Pass, candidates: list[tuple[str, TrajectoryRecord]]) -> None:
        """Step 5: the candidates rolled out together on the closed loop (``verify_s``); the answer is the acceptable one
        of least closed-loop J; where none is, the cheapest that breaks only closed-loop limits slowed down (:meth:`_slowed`),
        else the start with what it breaks."""
        t0 = time.perf_counter()
        twin = self.twins[p.gripper]
        sims = simulate_batch([rec.command for _, rec in candidates], twin, self.options)
        judged = [self._judge(p, label, rec, sim) for (label, rec), sim in zip(candidates, sims)]
        ok = [j for j in judged if not j["problems"]]
        slow = [j for j in judged if j["clear"]]
        if not ok and slow:
            ok = [x for x in [self._slowed(p, min(slow, key=lambda j: j["sim"].charge_C))] if not x["problems"]]
            judged += ok
        pick = min(ok, key=lambda j: j["sim"].charge_C) if ok else judged[0]
        p.verify_s = time.perf_counter() - t0
        for j in judged:
            if j is not pick:
                p.refinement[f"{j['label']}_closed_loop"] = {"charge_C": j["sim"].charge_C, "limit_ratio": dict(j["sim"].limit_ratio),
                                                              "problems": j["problems"]}
        p.refinement["used"] = pick["label"]
        rec, sim = pick["rec"], pick["sim"]
        p.command, p.id_record, p.sim_record, p.clearance, p.problems = rec.command, rec, sim, pick["clearance"], pick["problems"]
        p.charge_C, p.closed_loop_limit_ratio = sim.charge_C, dict(sim.limit_ratio)

    def _chance(self, p: Pass) -> None:
        """Step 6: an answer that is not a stored entry (interpolated, refined or slowed) played to the perturbed twins its
        entry was checked on (the library's distribution, the entry's stored samples and seed; ``verify_s``): where a
        figure exceeds the library's threshold the answer is not acceptable, as a stored entry would be marked. Its
        figures go to ``answer_ensemble``. A library whose spec names no robust step (one not made by plir library
        build) or whose distribution is not one the package ships is not checked, and the note says so."""
        from plir_twin.library.compute import distribution_of, ensemble, marks_of, spec_distribution

        spec = self.library.spec or {}
        name = spec_distribution(spec)
        path = data_path("models", name)
        if "robust" not in spec or not path.is_file():
            why = "its spec names no robust step" if "robust" not in spec else f"its distribution {name} is not one the package ships"
            p.note += f"; not checked on perturbed twins ({why})"
            return
        t0 = time.perf_counter()
        if self._distribution is None:
            self._distribution = distribution_of(str(path))
        stored = p.entry.metrics.get("ensemble", {})
        ens = ensemble(p.command, p.scenario, self.params, self._distribution, int(stored.get("samples", 32)), int(stored.get("seed", 1)))
        p.verify_s += time.perf_counter() - t0
        p.answer_ensemble = {k: ens.get(k) for k in ENSEMBLE_KEYS + ("p_limit_any",)}
        p.refinement["answer_ensemble"] = p.answer_ensemble  # kept where step 7 answers with a stored entry instead
        marks = marks_of(ens, float(spec["robust"].get("threshold", 0.05)))
        if marks:
            p.problems = [f"the {p.refinement['used']} answer is not checked by the library's build and fails on its entry's perturbed twins "
                          f"({'; '.join(marks)}), where the stored entries keep each figure within the threshold"]

    def _judge(self, p: Pass, label: str, rec: TrajectoryRecord, sim: TrajectoryRecord) -> dict:
        """One candidate's verdict: both paths' clearance (JSON), whether they keep it, and every problem in words (the
        clearance, the closed loop's limits: the robot's)."""
        checker = checker_for(p.scenario, self.twins[p.gripper])
        req = p.scenario.avoidance.clearance
        paths = {"commanded": checker.path(rec).shifted(sim.trajectory_start_s - rec.trajectory_start_s), "simulated": checker.path(sim)}
        clear = [x for k, v in paths.items() for x in v.problems(req, k)]
        limits = [f"{k} limit broken on the closed loop (ratio {sim.limit_ratio[k]:.3f})" for k in broken_limits(sim)]
        return {"label": label, "rec": rec, "sim": sim, "clearance": {k: v.as_dict() for k, v in paths.items()}, "clear": not clear,
                "problems": clear + limits}

    def _slowed(self, p: Pass, j: dict) -> dict:
        """The candidate ``j`` (clear, breaking only closed-loop limits) with its interval times scaled up by the largest
        broken ratio (Section 2.3.4's time scaling, on the closed loop's ratios) and :data:`SLOW_MARGIN`, rolled out
        again, at most :data:`SLOW_STEPS` times: the first that keeps everything, else the last."""
        twin = self.twins[p.gripper]
        for step in range(SLOW_STEPS):
            factor = max(j["sim"].limit_ratio[k] for k in broken_limits(j["sim"])) * (1.0 + SLOW_MARGIN)
            c = j["rec"].command
            cmd = command_at(p.scenario, c.interval_times_s * factor, twin, c.waypoint_q)
            rec = self.ev.evaluate(cmd)
            j = self._judge(p, f"{j['label']} slowed x{factor:.3f}", rec, simulate_batch([cmd], twin, self.options)[0])
            if not j["problems"] or not j["clear"] or not broken_limits(j["sim"]):
                return j
        return j


def nearest(cls: ObstacleClass, dims: dict, entries: list[Entry]) -> list[tuple[float, Entry]]:
    """(distance, entry) of every entry, nearest first: Euclidean distance in the class's normalised dimension space
    (module docstring, step 1), ties by entry id."""
    x = cls.normalised(dims)
    ranked = [(float(np.linalg.norm(cls.normalised(e.dimensions) - x)), e) for e in entries]
    return sorted(ranked, key=lambda de: (de[0], de[1].id))


def interpolate(ranked: list[tuple[float, Entry]], z_start: float | None = None, command_of=None) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Step 3 of the module docstring: (waypoints (n + 1, 3) m, interval times (n,) s, the entries used with their
    distances and weights) from the nearest unmarked entries with the nearest entry's number of waypoints; the
    first waypoint at (0, 0, ``z_start``) where given (the rear). ``command_of``: an entry's Command (default
    :meth:`Entry.command`, a read of its NPZ)."""
    command_of = command_of or (lambda e: e.command())
    first = command_of(ranked[0][1])
    n = len(first.waypoints)
    group, most = [], 2 ** varying(e for _, e in ranked)
    for d, e in ranked:
        if len(group) >= most:
            break
        if e.status != "ok":
            continue
        c = first if e is ranked[0][1] else command_of(e)
        if len(c.waypoints) == n:
            group.append((d, e, c))
    if len(group) < 2:
        group = [(ranked[0][0], ranked[0][1], first)]
    d = np.array([g[0] for g in group])
    w = np.where(d <= 1e-12, 1.0, 0.0) if np.any(d <= 1e-12) else 1.0 / d ** IDW_POWER
    w = w / w.sum()
    waypoints = sum(wi * np.asarray(c.waypoints, float) for wi, (_, _, c) in zip(w, group))
    times = sum(wi * np.asarray(c.interval_times_s, float) for wi, (_, _, c) in zip(w, group))
    if z_start is not None:
        waypoints[0] = [0.0, 0.0, z_start]
    used = [{"id": e.id, "distance": float(di), "weight": float(wi)} for (di, e, _), wi in zip(group, w)]
    return waypoints, np.asarray(times, float), used


def varying(entries) -> int:
    """How many dimensions the entries' values differ in (a grid over length alone: 1)."""
    values: dict[str, set] = {}
    for e in entries:
        for k, v in e.dimensions.items():
            values.setdefault(k, set()).add(v)
    return sum(len(v) > 1 for v in values.values())


def stored(entry: Entry) -> tuple[Command, np.ndarray, np.ndarray]:
    """The entry's command, its simulated frames' ``sim_qpos`` (K, nq) and ``time_s`` (K,), from one read of its NPZ
    (store.py's :meth:`Entry.command`, :meth:`Entry.sim_qpos` and :meth:`Entry.time_s` read it once each)."""
    try:
        with np.load(entry.npz_path, allow_pickle=False) as z:
            return Command.from_arrays(z), np.asarray(z["sim_qpos"], float), np.asarray(z["time_s"], float)
    except (OSError, ValueError, KeyError) as exc:
        raise LibraryError(f"{entry.npz_path}: entry {entry.id}'s command and simulated path cannot be read ({exc})") from None


def stored_path(entry: Entry, q: np.ndarray, t: np.ndarray, checker, command, params: Params) -> StoredPath:
    """The entry's stored simulated frames ``q`` (K, nq) at ``t`` (K,) as a path for ``checker`` (its model's ``qpos``):
    the detached gripper's centre from the frames' kinematics, the trajectory's start from the command's lead-in hold
    (``protocol.pre_hold`` by default)."""
    m, d = checker.model, checker.data
    if q.ndim != 2 or q.shape[1] != m.nq or len(q) != len(t):
        raise LibraryError(f"{entry.npz_path}: sim_qpos {q.shape} and time_s {t.shape} do not fit the model ({m.nq} joint positions)")
    site = m.site(checker.config.ee_site).id
    ee = np.empty((len(q), 3))
    for k in range(len(q)):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(m, d)
        ee[k] = d.site_xpos[site]
    pre = command.pre_hold_s if command.pre_hold_s is not None else float(params["protocol.pre_hold"])
    return StoredPath(t, {"qpos": q}, ee, float(pre))


def query(library: Library, scenario: Scenario, params: Params | Twins | None = None, options: Options | None = None) -> QueryResult:
    """The library's answer for ``scenario``'s [instance] (module docstring). ``params``: the parameter set the library
    was opened for, or its Twins (reused: pass a :class:`Querier` or its Twins to keep the compiled models)."""
    return Querier(library, params, options).query(scenario)
