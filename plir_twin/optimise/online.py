"""Online optimisation that pays for itself on the robot (issue 28; Section 4.3.3's test).

Section 4.3.3: ITO on the ID model took 2 s to save 0.31 C on trajectory 2, and at I_C = 0.75 A those 2 s cost 1.5 C.
:func:`online` is the pipeline a robot meeting an unknown obstacle would run, judged by that test: I_C x (the
optimisation's time, s) <= :data:`PAYS_SHARE` x (the charge, C, it saves against the feasible time-scaled baseline of
the same planned path, both rolled out on the closed loop). Per manoeuvre: **plan** (``plan_s``: the planner or the
scenario's waypoints, and the time-scaled baseline), **optimise** (``optimise_s``: guarded ITO on the ID model from
the baseline, stopped when a further iteration no longer saves ten times what it costs (:data:`STEP`,
:data:`STOP_WINDOW`), then the baseline and the candidate rolled out together on the closed loop, ``verify_s``),
**decide** (the candidate only where its closed-loop J and settled charge are no higher, it keeps the clearance,
breaks no limit, lags within :data:`plir_twin.sim.settle.LAG_TOL_M` and pays; else the baseline, with ``reason``).

``computing_charge_C`` is I_C x ``optimise_s`` (wall time; ``optimise_cpu_s`` beside it); the rollouts in the summary
are the twin's, not a robot's. Each step in full, and what was measured: docs/optimisation.md#online-optimisation-optimiseonlinepy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize

from plir_twin.exceptions import PlanningError, ScenarioError
from plir_twin.model.twin import Twins
from plir_twin.optimise.guard import Constraint, best_point, broken_limits
from plir_twin.optimise.intervals import ITO_BOUNDS, Objective
from plir_twin.params import Params
from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes
from plir_twin.plan.clearance import checker_for
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import LAG_TOL_M
from plir_twin.sim.solver import solve

#: The test of Section 4.3.3 made a rule: the computing charge at most this share of the charge saved.
PAYS_SHARE = 0.1
#: The simplex's initial step, of each baseline interval time (a local search round a point already on the limits).
STEP = 0.1
#: The stopping rule's window (Nelder-Mead iterations).
STOP_WINDOW = 3
#: At most this many ID-model evaluations (the start and the simplex included).
MAX_EVALUATIONS = 60


@dataclass
class Pass:
    """One manoeuvre of the online pipeline (module docstring). Charges in C, times in s."""

    scenario: Scenario  # the planned manoeuvre (its waypoints; the rear frame's boxes for a rear pass)
    plan_s: float
    baseline: TrajectoryRecord  # the time-scaled baseline on the ID model
    result: TrajectoryRecord  # the ID-model record of the command used (the baseline's where it is kept)
    baseline_sim: TrajectoryRecord | None = None  # both on the closed loop
    result_sim: TrajectoryRecord | None = None
    optimise_s: float = 0.0
    optimise_cpu_s: float = 0.0
    verify_s: float = 0.0
    evaluations: int = 0
    iterations: int = 0
    component_current_A: float = 0.75
    optimised: bool = False  # the optimised command is used
    candidate: TrajectoryRecord | None = None  # the optimised candidate's ID-model record, where it was rolled out to decide
    candidate_charge_C: float | None = None  # the optimised candidate's closed-loop J and settled charge, where rolled out
    candidate_settled_C: float | None = None
    success: bool = True
    reason: str = ""
    note: str = ""  # why the baseline was kept, where it was
    clearance: dict = field(default_factory=dict)  # "baseline"/"result" -> {"commanded", "simulated"}

    @property
    def computing_charge_C(self) -> float:
        return self.component_current_A * self.optimise_s

    def settled(self, which: str) -> dict:
        """The closed-loop record's ``settle`` block (:mod:`plir_twin.sim.settle`) of "baseline" or "result"; {} without one."""
        rec = self.baseline_sim if which == "baseline" else self.result_sim
        return rec.closed_loop.settle if rec is not None else {}

    @property
    def saved_C(self) -> float:
        """The settled charge saved against the baseline (C; 0 where the baseline is kept or nothing was rolled out)."""
        b, r = self.settled("baseline"), self.settled("result")
        return float(b["charge_C"] - r["charge_C"]) if b and r else 0.0

    @property
    def candidate_saved_C(self) -> float | None:
        """The settled charge the optimised candidate would save against the baseline (C; None where none was rolled out)."""
        b = self.settled("baseline")
        return float(b["charge_C"] - self.candidate_settled_C) if b and self.candidate_settled_C is not None else None

    def summary(self) -> dict:
        """The ``online`` JSON block of one manoeuvre (null where the planner gave no trajectory)."""
        saved, cand_saved = self.saved_C, self.candidate_saved_C
        share = self.computing_charge_C / saved if saved > 0 else None
        sim = lambda rec, f: f(rec) if rec is not None else None  # noqa: E731
        b, r = self.settled("baseline"), self.settled("result")
        return {
            "gripper": self.scenario.gripper, "plan_s": self.plan_s, "optimise_s": self.optimise_s, "optimise_cpu_s": self.optimise_cpu_s,
            "verify_s": self.verify_s, "computing_charge_C": self.computing_charge_C, "component_current_A": self.component_current_A,
            "baseline_charge_C": sim(self.baseline_sim, lambda x: x.charge_C), "charge_C": sim(self.result_sim, lambda x: x.charge_C),
            "baseline_settled_charge_C": b.get("charge_C"), "settled_charge_C": r.get("charge_C"),
            "saved_C": saved, "computing_share": share, "pays": share is not None and share <= PAYS_SHARE,
            "optimised": self.optimised, "method": "ito" if self.optimised else "baseline",
            "candidate_charge_C": self.candidate_charge_C, "candidate_settled_charge_C": self.candidate_settled_C,
            "candidate_saved_C": cand_saved, "candidate_share": self.computing_charge_C / cand_saved if cand_saved is not None and cand_saved > 0 else None,
            "candidate_interval_times_s": sim(self.candidate, lambda x: x.interval_times_s.tolist()),
            "evaluations": self.evaluations, "iterations": self.iterations,
            "baseline_id_charge_C": sim(self.baseline, lambda x: x.charge_C), "id_charge_C": sim(self.result, lambda x: x.charge_C),
            "interval_times_s": sim(self.result, lambda x: x.interval_times_s.tolist()),
            "baseline_interval_times_s": sim(self.baseline, lambda x: x.interval_times_s.tolist()),
            "lag_m": r.get("lag_m"), "baseline_lag_m": b.get("lag_m"),
            "clearance": self.clearance, "success": self.success, "reason": self.reason, "note": self.note,
        }


@dataclass
class OnlineResult:
    """Every manoeuvre of a scenario's online run: ``passes`` (one, or front and rear in automatic mode)."""

    passes: list[Pass]
    mode: str

    @property
    def success(self) -> bool:
        return all(p.success for p in self.passes)

    @property
    def reason(self) -> str:
        return "; ".join(f"{p.scenario.gripper}: {p.reason}" for p in self.passes if p.reason)

    def summary(self) -> dict:
        """The JSON ``online`` block: one manoeuvre's keys (:meth:`Pass.summary`); with several, their sums (charges and
        times), the share and ``pays`` of the sums, and ``passes`` with each one's block."""
        blocks = [p.summary() for p in self.passes]
        if len(blocks) == 1:
            return {**blocks[0], "mode": self.mode}
        keys = ("plan_s", "optimise_s", "optimise_cpu_s", "verify_s", "computing_charge_C", "baseline_charge_C", "charge_C",
                "baseline_settled_charge_C", "settled_charge_C", "saved_C")
        out = {k: float(sum(b[k] for b in blocks)) if all(b[k] is not None for b in blocks) else None for k in keys}
        share = out["computing_charge_C"] / out["saved_C"] if out["saved_C"] else None
        out.update(computing_share=share, pays=share is not None and share <= PAYS_SHARE, optimised=any(b["optimised"] for b in blocks),
                   success=self.success, reason=self.reason, mode=self.mode, passes=blocks)
        return out


def _planned(scenario: Scenario, twins: Twins) -> list[tuple[Scenario, TrajectoryRecord, float, str]]:
    """(manoeuvre scenario, time-scaled baseline on the ID model, plan_s, problem) of each manoeuvre; problem is "" when
    the plan is acceptable."""
    mode = scenario.avoidance.mode
    t0 = time.perf_counter()
    if mode not in ("manual", "automatic"):
        sc = replace(scenario, interval_times=None)  # the time-scaled baseline, whatever times the scenario gives
        rec = solve(sc, twins[sc.gripper])
        return [(sc, rec, time.perf_counter() - t0, "")]
    try:
        mans = avoid(scenario, twins)
    except PlanningError as exc:
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    plan_s = time.perf_counter() - t0
    out = []
    for m in mans:
        sc = replace(scenario, gripper=m.gripper, waypoints=m.waypoints, interval_times=None)
        if m.gripper == "rear":
            sc = replace(sc, obstacles=tuple(rear_frame_boxes(scenario.obstacles, float(mans[0].waypoints[-1][2]))))
        problem = "" if m.status == OK else f"{m.status}: {m.message}"
        out.append((sc, m.record, plan_s * m.plan_s / max(sum(x.plan_s for x in mans), 1e-12), problem))
    return out


#: The computing time one ID-model evaluation (with its clearance check) is charged at by the stopping rule (s):
#: measured on clamp.toml at one core, 3.2 ms at best (11 ms median on the loaded 2-core machine). A fixed figure,
#: not the wall clock, so that the same inputs stop at the same iteration (the brief: same inputs, same outputs);
#: ``optimise_s`` and ``computing_charge_C`` stay the measured wall time.
EVALUATION_S = 0.0032


class _Stop:
    """Nelder-Mead's callback: stop once the last :data:`STOP_WINDOW` iterations saved less than 1 / share times the
    charge they cost, at :data:`EVALUATION_S` per evaluation (module docstring)."""

    def __init__(self, obj: Objective, amps: float, share: float):
        self.obj, self.amps, self.share = obj, amps, share
        self.marks: list[tuple[float, float]] = [(self._evaluations(), self._best())]

    def _evaluations(self) -> float:
        return EVALUATION_S * len(self.obj.trace)

    def _best(self) -> float:
        return best_point(obj.points()).cost_C if (obj := self.obj).points() else float("inf")

    def __call__(self, intermediate_result=None):
        self.marks.append((self._evaluations(), self._best()))
        if len(self.marks) > STOP_WINDOW:
            (t_a, c_a), (t_b, c_b) = self.marks[-STOP_WINDOW - 1], self.marks[-1]
            if (c_a - c_b) * self.share < self.amps * (t_b - t_a):
                raise StopIteration


def _ito(sc: Scenario, ev: IDModelEvaluator, baseline: TrajectoryRecord, amps: float, share: float, max_evaluations: int):
    """Warm-started guarded ITO with the stopping rule: (best feasible point, the start's point, iterations)."""
    obj = Objective(sc, "ito", ev, Constraint(sc, ev))
    lo, hi = ITO_BOUNDS
    x0 = np.clip(baseline.interval_times_s, lo, hi)
    start = obj.point(x0)
    simplex = np.vstack([x0] + [np.clip(x0 + STEP * x0[i] * e, lo, hi) for i, e in enumerate(np.eye(len(x0)))])
    stop = _Stop(obj, amps, share)
    res = minimize(obj, x0, method="Nelder-Mead", bounds=[(lo, hi)] * len(x0), callback=stop,
                   options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-3, "maxfev": max(1, max_evaluations - 1)})
    return best_point(obj.points()), start, int(res.nit), len(obj.trace)


def _clearance(sc: Scenario, twin, commanded: TrajectoryRecord, simulated: TrajectoryRecord) -> tuple[dict, list[str]]:
    """Both paths' clearance (JSON) and what they break, in words."""
    if not sc.obstacles:
        return {}, []
    checker = checker_for(sc, twin)
    paths = {"commanded": checker.path(commanded).shifted(simulated.trajectory_start_s - commanded.trajectory_start_s),
             "simulated": checker.path(simulated)}
    req = sc.avoidance.clearance
    return {k: v.as_dict() for k, v in paths.items()}, [p for k, v in paths.items() for p in v.problems(req, k)]


def _decide(p: Pass, cand_sim: TrajectoryRecord, cand_problems: list[str], share: float) -> str:
    """Why the candidate is not used ("" when it is: module docstring, step 3)."""
    b, c = p.baseline_sim, cand_sim
    qb, qc = b.closed_loop.settle["charge_C"], c.closed_loop.settle["charge_C"]
    if cand_problems:
        return "the optimised candidate is not feasible on the closed loop (" + "; ".join(cand_problems) + ")"
    if c.charge_C > b.charge_C or qc > qb:
        return (f"the optimised candidate costs more on the closed loop (J {c.charge_C:.3f} C against {b.charge_C:.3f} C, "
                f"settled {qc:.3f} C against {qb:.3f} C)")
    if c.closed_loop.settle["lag_m"] > LAG_TOL_M:
        return f"the optimised candidate lags {c.closed_loop.settle['lag_m'] * 1000:.1f} mm at its window's end (at most {LAG_TOL_M * 1000:.0f} mm)"
    cost = p.component_current_A * p.optimise_s
    if cost > share * (qb - qc):
        return (f"it does not pay: {qb - qc:.3f} C saved on the closed loop for {cost:.3f} C of computing "
                f"(share {cost / max(qb - qc, 1e-12):.2f}, at most {share:g})")
    return ""


def _one(sc: Scenario, baseline: TrajectoryRecord, plan_s: float, problem: str, ev: IDModelEvaluator, options: Options,
         share: float, max_evaluations: int) -> Pass:
    """Steps 2 and 3 of the module docstring for one planned manoeuvre."""
    twin = ev.twins[sc.gripper]
    amps = float(ev.params["battery.component_current"])
    p = Pass(sc, plan_s, baseline, baseline, component_current_A=amps)
    if baseline is None:  # the planner found no trajectory to time-scale
        p.success, p.reason, p.note = False, problem or "no planned trajectory", "nothing to optimise"
        return p
    commanded = checker_for(sc, twin).path(baseline).problems(sc.avoidance.clearance, "commanded") if sc.obstacles else []
    base_problems = ([problem] if problem else []) + [f"{k} limit broken" for k in broken_limits(baseline)] + commanded
    t0, c0 = time.perf_counter(), time.process_time()
    cand = None
    if not base_problems:
        best, start, p.iterations, p.evaluations = _ito(sc, ev, baseline, amps, share, max_evaluations)
        if best.feasible and best.cost_C < start.cost_C - 1e-9:
            cand = best.record
    t_ito, c_ito = time.perf_counter(), time.process_time()
    sims = simulate_batch([baseline.command] + ([cand.command] if cand is not None else []), twin, options)
    p.baseline_sim = p.result_sim = sims[0]
    if cand is not None:  # the deciding rollouts count as computing; the baseline's alone is only the report's
        p.verify_s = time.perf_counter() - t_ito
        t_ito, c_ito = time.perf_counter(), time.process_time()
    p.optimise_s, p.optimise_cpu_s = t_ito - t0, c_ito - c0
    p.clearance["baseline"], problems = _clearance(sc, twin, baseline, sims[0])
    problems = base_problems + [x for x in problems if x.startswith("the simulated")]
    if problems:
        p.success = False
        p.reason = "the time-scaled baseline is not acceptable: " + "; ".join(problems)
        p.note = "no optimisation from an infeasible baseline"
        return p
    if cand is None:
        p.note = "ITO found nothing below the baseline on the ID model: the baseline is kept"
        p.clearance["result"] = p.clearance["baseline"]
        return p
    clear, cand_problems = _clearance(sc, twin, cand, sims[1])
    p.candidate, p.candidate_charge_C, p.candidate_settled_C = cand, sims[1].charge_C, sims[1].closed_loop.settle["charge_C"]
    why = _decide(p, sims[1], cand_problems + [f"{k} limit broken" for k in broken_limits(cand)], share)
    if why:
        p.note = why + ": the baseline is kept"
        p.clearance["result"] = p.clearance["baseline"]
        return p
    p.result, p.result_sim, p.optimised = cand, sims[1], True
    p.clearance["result"] = clear
    return p


def online(scenario: Scenario, params: Params | Twins | None = None, options: Options | None = None, *,
           share: float = PAYS_SHARE, max_evaluations: int = MAX_EVALUATIONS) -> OnlineResult:
    """Plan, time-scale and optimise a scenario's manoeuvres online, and judge each by Section 4.3.3's test (module
    docstring). ``params``: the parameter set or its :class:`~plir_twin.model.twin.Twins` (reused: pass it to keep
    compiled models between calls); ``options``: the closed loop's (default: the lab's holds, ideal sensors);
    ``share``: the largest computing share that pays. ``success`` is false (with ``reason``) where the planned
    manoeuvre or its time-scaled baseline is not acceptable (a collision, the clearance not kept, operator assistance);
    a baseline kept because no optimisation paid is a success, and its ``note`` says why."""
    if not 0.0 < share <= 1.0:
        raise ScenarioError(f"share must be in (0, 1], got {share:g}")
    if max_evaluations < 2:
        raise ScenarioError(f"max_evaluations must be >= 2, got {max_evaluations}")
    twins = params if isinstance(params, Twins) else Twins(params)
    ev = IDModelEvaluator(twins)
    opts = options if options is not None else Options()
    passes = [_one(sc, rec, plan_s, problem, ev, opts, share, max_evaluations) for sc, rec, plan_s, problem in _planned(scenario, twins)]
    return OnlineResult(passes, scenario.avoidance.mode)
