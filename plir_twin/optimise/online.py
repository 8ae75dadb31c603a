"""Online optimisation that pays for itself on the robot (issue 28; Section 4.3.3's test).

:func:`online` is the pipeline a robot meeting an unknown obstacle runs, judged by Section 4.3.3's test: I_C x (the
on-board computing of the optimisation, s) <= :data:`PAYS_SHARE` x (the settled charge, C, it saves against the
feasible time-scaled baseline of the same path, both rolled out on the closed loop). Per manoeuvre:

1. **plan** (``plan_s``): the waypoints and the time-scaled baseline (eq. 2.20); not charged (the baseline needs them).
2. **optimise on board** (``optimise_cpu_s``, of which ``computing_charge_C`` is I_C times): guarded ITO on the
   on-board objective (:mod:`plir_twin.optimise.onboard`), warm-started at the baseline's times, stopped when a
   further iteration no longer saves ten times its cost (:data:`EVALUATION_S`); the keep-or-baseline **decision**
   reads on-board numbers only.
3. **measure** (``verify_s``, not on board: the twin standing in for the robot): baseline, candidate and result
   rolled out on the closed loop; a decision proved wrong there makes the pass unsuccessful, with that reason.

``computing_share`` is the on-board accounting, ``computing_share_with_rollouts`` the other. The steps, the rule and
what was measured: docs/optimisation.md#online-optimisation-optimiseonlinepy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize

from plir_twin.exceptions import PlanningError, ReachabilityError, ScenarioError
from plir_twin.model.twin import Twins
from plir_twin.optimise.guard import Constraint, broken_limits
from plir_twin.optimise.intervals import ITO_BOUNDS, Objective
from plir_twin.optimise.onboard import Onboard, Prediction
from plir_twin.optimise.reference import clearance_gradient, least_push
from plir_twin.params import Params
from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes
from plir_twin.plan.clearance import checker_for
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import LAG_TOL_M, settle_of
from plir_twin.sim.solver import solve

#: The test of Section 4.3.3 made a rule: the computing charge at most this share of the charge saved.
PAYS_SHARE = 0.1
#: The simplex's initial step, of each baseline interval time (a local search round a point already on the limits).
STEP = 0.1
#: The stopping rule's window (Nelder-Mead iterations).
STOP_WINDOW = 3
#: At most this many ID-model evaluations (the start and the simplex included).
MAX_EVALUATIONS = 60
#: The on-board objective's penalty per coulomb of predicted J above the baseline's predicted J (C/C): the candidate
#: must not buy a lower settled charge with a costlier window (the acceptance: closed-loop J never above the baseline's).
K_WINDOW = 10.0
#: The penalty per metre of predicted lag beyond :data:`plir_twin.sim.settle.LAG_TOL_M` (C/m; 1 C per mm).
K_LAG_C_PER_M = 1000.0


@dataclass
class Pass:
    """One manoeuvre of the online pipeline (module docstring). Charges in C, times in s."""

    scenario: Scenario  # the planned manoeuvre (its waypoints; the rear frame's boxes for a rear pass)
    plan_s: float
    baseline: TrajectoryRecord  # the time-scaled baseline on the ID model
    result: TrajectoryRecord  # the ID-model record of the command used (the baseline's where it is kept)
    baseline_sim: TrajectoryRecord | None = None  # both on the closed loop (the twin's measurement, not on board)
    result_sim: TrajectoryRecord | None = None
    optimise_s: float = 0.0  # on board: the objective built, the optimisation and the decision (wall time)
    optimise_cpu_s: float = 0.0  # the same span's CPU time: what computing_charge_C is of
    verify_s: float = 0.0  # the measuring rollouts (not on board; wall and CPU time)
    verify_cpu_s: float = 0.0
    evaluations: int = 0
    iterations: int = 0
    component_current_A: float = 0.75
    optimised: bool = False  # the optimised command is used
    candidate: TrajectoryRecord | None = None  # the optimised candidate's ID-model record, where ITO found one
    candidate_sim: TrajectoryRecord | None = None  # its closed-loop rollout (measured, whatever the decision)
    predicted_baseline: Prediction | None = None  # the on-board objective's numbers (plir_twin.optimise.onboard)
    predicted_candidate: Prediction | None = None
    success: bool = True
    reason: str = ""
    note: str = ""  # why the baseline was kept, where it was
    wrong: str = ""  # how the on-board decision was wrong on the closed loop ("" where it was right)
    clearance: dict = field(default_factory=dict)  # "baseline"/"result" -> {"commanded", "simulated"}
    push: dict | None = None  # the scenario's waypoints moved to keep the clearance (_pushed), None where they were not

    @property
    def computing_charge_C(self) -> float:
        """I_C x the on-board computing's CPU time (C; eq. 4.5)."""
        return self.component_current_A * self.optimise_cpu_s

    def settled(self, which: str) -> dict:
        """The closed-loop record's ``settle`` block (:mod:`plir_twin.sim.settle`) of "baseline", "result" or "candidate"; {} without one."""
        rec = {"baseline": self.baseline_sim, "result": self.result_sim, "candidate": self.candidate_sim}[which]
        return settle_of(rec)

    def _saved(self, which: str) -> float | None:
        b, r = self.settled("baseline"), self.settled(which)
        return float(b["charge_C"] - r["charge_C"]) if b and r else None

    @property
    def saved_C(self) -> float:
        """The settled charge saved against the baseline (C; 0 where the baseline is kept or nothing was rolled out)."""
        return (self._saved("result") or 0.0) if self.optimised else 0.0

    def _share(self, saved: float | None, rollouts: bool = False) -> float | None:
        cost = self.component_current_A * (self.optimise_cpu_s + (self.verify_cpu_s if rollouts else 0.0))
        return cost / saved if saved is not None and saved > 0 else None

    def _predicted(self) -> dict:
        pb, pc = self.predicted_baseline, self.predicted_candidate
        f = lambda pr, k: getattr(pr, k) if pr is not None else None  # noqa: E731
        return {"predicted_baseline_charge_C": f(pb, "charge_C"), "predicted_baseline_settled_charge_C": f(pb, "settled_C"),
                "predicted_candidate_charge_C": f(pc, "charge_C"), "predicted_candidate_settled_charge_C": f(pc, "settled_C"),
                "predicted_saved_C": pb.settled_C - pc.settled_C if pb is not None and pc is not None else None,
                "predicted_candidate_lag_m": f(pc, "lag_m")}

    def summary(self) -> dict:
        """The ``online`` JSON block of one manoeuvre (null where the planner gave no trajectory)."""
        saved, cand_saved = self.saved_C, self._saved("candidate")
        share = self._share(saved) if self.optimised else None
        sim = lambda rec, f: f(rec) if rec is not None else None  # noqa: E731
        b, r = self.settled("baseline"), self.settled("result")
        return {
            "gripper": self.scenario.gripper, "plan_s": self.plan_s, "optimise_s": self.optimise_s, "optimise_cpu_s": self.optimise_cpu_s,
            "verify_s": self.verify_s, "verify_cpu_s": self.verify_cpu_s, "computing_charge_C": self.computing_charge_C,
            "computing_charge_wall_C": self.component_current_A * self.optimise_s, "component_current_A": self.component_current_A,
            "baseline_charge_C": sim(self.baseline_sim, lambda x: x.charge_C), "charge_C": sim(self.result_sim, lambda x: x.charge_C),
            "baseline_settled_charge_C": b.get("charge_C"), "settled_charge_C": r.get("charge_C"),
            "saved_C": saved, "computing_share": share, "pays": share is not None and share <= PAYS_SHARE,
            "computing_share_with_rollouts": self._share(saved, True) if self.optimised else None, "accounting": "on-board",
            "optimised": self.optimised, "method": "ito (on-board objective)" if self.optimised else "baseline",
            "candidate_charge_C": sim(self.candidate_sim, lambda x: x.charge_C), "candidate_settled_charge_C": self.settled("candidate").get("charge_C"),
            "candidate_saved_C": cand_saved, "candidate_share": self._share(cand_saved),
            "candidate_share_with_rollouts": self._share(cand_saved, True),
            "candidate_interval_times_s": sim(self.candidate, lambda x: x.interval_times_s.tolist()), **self._predicted(),
            "evaluations": self.evaluations, "iterations": self.iterations,
            "baseline_id_charge_C": sim(self.baseline, lambda x: x.charge_C), "id_charge_C": sim(self.result, lambda x: x.charge_C),
            "interval_times_s": sim(self.result, lambda x: x.interval_times_s.tolist()),
            "baseline_interval_times_s": sim(self.baseline, lambda x: x.interval_times_s.tolist()),
            "lag_m": r.get("lag_m"), "baseline_lag_m": b.get("lag_m"), "decision_wrong": bool(self.wrong),
            "clearance": self.clearance, "success": self.success, "reason": self.reason, "note": self.note,
            "pushed_m": None if self.push is None else self.push["push_m"], "push": self.push,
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
        keys = ("plan_s", "optimise_s", "optimise_cpu_s", "verify_s", "verify_cpu_s", "computing_charge_C", "computing_charge_wall_C",
                "baseline_charge_C", "charge_C",
                "baseline_settled_charge_C", "settled_charge_C", "saved_C")
        out = {k: float(sum(b[k] for b in blocks)) if all(b[k] is not None for b in blocks) else None for k in keys}
        share = out["computing_charge_C"] / out["saved_C"] if out["saved_C"] and out["saved_C"] > 0 else None
        with_rollouts = (out["computing_charge_C"] + sum(b["component_current_A"] * b["verify_cpu_s"] for b in blocks if b["optimised"])) / out["saved_C"] \
            if out["saved_C"] and out["saved_C"] > 0 else None
        out.update(computing_share=share, computing_share_with_rollouts=with_rollouts, accounting="on-board")
        out.update(pays=share is not None and share <= PAYS_SHARE, optimised=any(b["optimised"] for b in blocks),
                   success=self.success, reason=self.reason, mode=self.mode, passes=blocks)
        return out


def _planned(scenario: Scenario, twins: Twins) -> list[tuple[Scenario, TrajectoryRecord, float, str]]:
    """(manoeuvre scenario, time-scaled baseline on the ID model, plan_s, problem) of each manoeuvre; problem is "" when
    the plan is acceptable."""
    mode = scenario.avoidance.mode
    t0 = time.perf_counter()
    if mode not in ("manual", "automatic"):
        sc = replace(scenario, interval_times=None)  # the time-scaled baseline, whatever times the scenario gives
        sc, rec, push = _pushed(sc, solve(sc, twins[sc.gripper]), twins)
        return [(sc, rec, time.perf_counter() - t0, "", push)]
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
        out.append((sc, m.record, plan_s * m.plan_s / max(sum(x.plan_s for x in mans), 1e-12), problem, None))
    return out


def _pushed(sc: Scenario, rec: TrajectoryRecord, twins: Twins) -> tuple[Scenario, TrajectoryRecord, dict | None]:
    """The scenario's own waypoints (``mode = "off"``) where their time-scaled baseline keeps the clearance on its
    commanded path; else the nearest waypoints whose baseline does (the feasible reference's push,
    :func:`plir_twin.optimise.reference.least_push`, along the commanded clearance's gradient at the baseline's
    times): what a robot must plan before it can move. (scenario, baseline, push) with ``push`` None where nothing
    moved, else {"push_m", "from_m" (the commanded clearance before), "tried"}; the original where no push kept it."""
    twin = twins[sc.gripper]
    if not sc.obstacles:
        return sc, rec, None
    chk = checker_for(sc, twin)
    need = sc.avoidance.clearance
    before = chk.path(rec)
    if not before.problems(need, "commanded"):
        return sc, rec, None
    g = clearance_gradient(sc, IDModelEvaluator(twins), rec.interval_times_s)
    if not np.linalg.norm(g) > 0.0:
        return sc, rec, {"push_m": None, "from_m": before.obstacles.distance_m, "tried": []}

    def attempt(s2: Scenario):
        try:
            r = solve(s2, twin)
        except (ScenarioError, ReachabilityError):  # a pushed waypoint out of reach
            return None
        return not chk.path(r).problems(need, "commanded") and not broken_limits(r), r

    found, tried = least_push(sc, g, attempt)
    info = {"push_m": None if found is None else float(found[0]), "from_m": float(before.obstacles.distance_m),
            "tried": [[s, None if r is None else bool(r[0])] for s, r in tried]}
    return (sc, rec, info) if found is None else (found[1], found[2][1], info)


#: The on-board computing one evaluation (the candidate's IK and spline, the ID model, its clearance check and the
#: on-board objective) is charged at by the stopping rule and the decision (s): measured on clamp.toml at one core,
#: 4.5 ms (CPU time, load 3; docs/optimisation.md). A fixed figure, not the clock, so that the same inputs stop at the
#: same iteration and decide alike (the brief: same inputs, same outputs); ``computing_charge_C`` stays the measured
#: CPU time, and the twin's verdict (``pays``) is of it.
EVALUATION_S = 0.0045


class _Objective:
    """The on-board objective of ITO's interval times (module docstring, step 2): the predicted settled charge plus
    ITO's limit penalties (eq. 4.3), the clearance penalty, :data:`K_WINDOW` x the predicted J above the baseline's and
    :data:`K_LAG_C_PER_M` x the predicted lag beyond the tolerance."""

    def __init__(self, sc: Scenario, ev: IDModelEvaluator, onboard: Onboard):
        self.ito = Objective(sc, "ito", ev, Constraint(sc, ev))
        self.onboard = onboard
        self.base: Prediction | None = None
        self.cache: dict[tuple, tuple[float, bool, Prediction, object]] = {}

    def evaluate(self, x) -> tuple[float, bool, Prediction, object]:
        """(cost C, feasible on board, prediction, the ITO point) at interval times ``x`` (s), cached."""
        p = self.ito.point(x)
        key = tuple(p.x)
        if key not in self.cache:
            pr = self.onboard.predict(p.record)
            over = 0.0 if self.base is None else max(0.0, pr.charge_C - self.base.charge_C)
            lag = max(0.0, pr.lag_m - LAG_TOL_M)
            cost = pr.settled_C + (p.cost_C - p.record.charge_C) + K_WINDOW * over + K_LAG_C_PER_M * lag
            self.cache[key] = (cost, p.feasible and over == 0.0 and lag == 0.0, pr, p)
        return self.cache[key]

    def __call__(self, x) -> float:
        return self.evaluate(x)[0]

    def best(self) -> tuple[float, bool, Prediction, object]:
        """The lowest-cost point that is feasible on board, else the lowest-cost point."""
        vals = list(self.cache.values())
        return min([v for v in vals if v[1]] or vals, key=lambda v: v[0])


class _Stop:
    """Nelder-Mead's callback: stop once the last :data:`STOP_WINDOW` iterations saved less than 1 / share times the
    charge they cost, at :data:`EVALUATION_S` per evaluation (module docstring)."""

    def __init__(self, obj: _Objective, amps: float, share: float):
        self.obj, self.amps, self.share = obj, amps, share
        self.marks: list[tuple[float, float]] = [self._mark()]

    def _mark(self) -> tuple[float, float]:
        return EVALUATION_S * len(self.obj.cache), self.obj.best()[0]

    def __call__(self, intermediate_result=None):
        self.marks.append(self._mark())
        if len(self.marks) > STOP_WINDOW:
            (t_a, c_a), (t_b, c_b) = self.marks[-STOP_WINDOW - 1], self.marks[-1]
            if (c_a - c_b) * self.share < self.amps * (t_b - t_a):
                raise StopIteration


def _ito(obj: _Objective, baseline: TrajectoryRecord, amps: float, share: float, max_evaluations: int):
    """Warm-started ITO on the on-board objective with the stopping rule: (best point, the start's, iterations)."""
    lo, hi = ITO_BOUNDS
    x0 = np.clip(baseline.interval_times_s, lo, hi)
    start = obj.evaluate(x0)
    obj.base = start[2]
    obj.cache.clear()
    start = obj.evaluate(x0)  # its cost with the baseline's own prediction as the reference
    simplex = np.vstack([x0] + [np.clip(x0 + STEP * x0[i] * e, lo, hi) for i, e in enumerate(np.eye(len(x0)))])
    res = minimize(obj, x0, method="Nelder-Mead", bounds=[(lo, hi)] * len(x0), callback=_Stop(obj, amps, share),
                   options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-3, "maxfev": max(1, max_evaluations - 1)})
    return obj.best(), start, int(res.nit)


def _clearance(sc: Scenario, twin, commanded: TrajectoryRecord, simulated: TrajectoryRecord) -> tuple[dict, list[str]]:
    """Both paths' clearance (JSON) and what they break, in words."""
    if not sc.obstacles:
        return {}, []
    checker = checker_for(sc, twin)
    paths = {"commanded": checker.path(commanded).shifted(simulated.trajectory_start_s - commanded.trajectory_start_s),
             "simulated": checker.path(simulated)}
    req = sc.avoidance.clearance
    return {k: v.as_dict() for k, v in paths.items()}, [p for k, v in paths.items() for p in v.problems(req, k)]


def _onboard_decision(p: Pass, evaluations: int, share: float) -> str:
    """Why the candidate is not used, read from on-board numbers only ("" when it is: module docstring, step 2). The
    saving it must pay for is the smaller of the predicted J's and the predicted settled charge's: the objective
    predicts the closed loop's J to 1-4% and ranks it (Spearman 0.73-0.99), its settled charge far less well (the
    hold's stick-slip, docs/optimisation.md), so the decision does not count on the settled part alone."""
    pb, pc = p.predicted_baseline, p.predicted_candidate
    dq, dj = pb.settled_C - pc.settled_C, pb.charge_C - pc.charge_C
    saving = min(dq, dj)
    if saving <= 0:
        return (f"the on-board objective predicts no saving (J {pc.charge_C:.3f} C against {pb.charge_C:.3f} C, settled "
                f"{pc.settled_C:.3f} C against {pb.settled_C:.3f} C)")
    cost = p.component_current_A * EVALUATION_S * evaluations
    if cost > share * saving:
        return (f"it would not pay: {saving:.3f} C predicted saving for {cost:.3f} C of computing ({evaluations} evaluations at "
                f"{EVALUATION_S * 1000:g} ms; share {cost / saving:.2f}, at most {share:g})")
    return ""


def _wrong(p: Pass, problems: list[str], share: float) -> str:
    """How the on-board decision to use the candidate was wrong on the closed loop ("" where it was right)."""
    b, c = p.baseline_sim, p.result_sim
    qb, qc = b.closed_loop.settle["charge_C"], c.closed_loop.settle["charge_C"]
    if problems:
        return "the optimised result is not feasible on the closed loop (" + "; ".join(problems) + ")"
    if c.charge_C > b.charge_C or qc > qb:
        return (f"the optimised result costs more on the closed loop (J {c.charge_C:.3f} C against {b.charge_C:.3f} C, "
                f"settled {qc:.3f} C against {qb:.3f} C)")
    if c.closed_loop.settle["lag_m"] > LAG_TOL_M:
        return f"the optimised result lags {c.closed_loop.settle['lag_m'] * 1000:.1f} mm at its window's end (at most {LAG_TOL_M * 1000:.0f} mm)"
    if p.computing_charge_C > share * (qb - qc):
        return (f"it does not pay: {qb - qc:.3f} C saved on the closed loop for {p.computing_charge_C:.3f} C of computing "
                f"(share {p.computing_charge_C / max(qb - qc, 1e-12):.2f}, at most {share:g})")
    return ""


def _optimise_on_board(p: Pass, ev: IDModelEvaluator, share: float, max_evaluations: int) -> None:
    """Step 2 of the module docstring: the objective, ITO and the decision; sets the candidate, the predictions,
    ``optimised``, ``note`` and the on-board times."""
    sc, baseline = p.scenario, p.baseline
    t0, c0 = time.perf_counter(), time.process_time()
    q = baseline.command.waypoint_q
    obj = _Objective(sc, ev, Onboard(ev.twins[sc.gripper], q[-1], sc.waypoints[-1]))
    best, start, p.iterations = _ito(obj, baseline, p.component_current_A, share, max_evaluations)
    p.evaluations = len(obj.cache) + 1  # the start is evaluated twice: once to be the reference, once against it
    p.predicted_baseline = start[2]
    if best[1] and best[0] < start[0] - 1e-9:
        p.candidate, p.predicted_candidate = best[3].record, best[2]
        p.note = _onboard_decision(p, p.evaluations, share)
        p.optimised = not p.note
    else:
        p.note = "ITO found nothing below the baseline on the on-board objective"
    p.optimise_s, p.optimise_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    if p.note:
        p.note += ": the baseline is kept"


def _measure(p: Pass, twin, options: Options, share: float, base_problems: list[str]) -> None:
    """Step 3 of the module docstring: the baseline, the candidate and the result rolled out on the closed loop (the
    twin's measurement, ``verify_s``), their clearance, and the verdict on the pass."""
    sc = p.scenario
    t0, c0 = time.perf_counter(), time.process_time()
    sims = simulate_batch([p.baseline.command] + ([p.candidate.command] if p.candidate is not None else []), twin, options)
    p.verify_s, p.verify_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    p.baseline_sim = p.result_sim = sims[0]
    p.clearance["baseline"], problems = _clearance(sc, twin, p.baseline, sims[0])
    problems = base_problems + [x for x in problems if x.startswith("the simulated")]
    if problems:
        p.success, p.optimised = False, False
        p.reason = "the time-scaled baseline is not acceptable: " + "; ".join(problems)
        p.note = "no optimisation from an infeasible baseline"
        return
    p.clearance["result"] = p.clearance["baseline"]
    if p.candidate is None:
        return
    p.candidate_sim = sims[1]
    clear, cand_problems = _clearance(sc, twin, p.candidate, sims[1])
    if not p.optimised:
        return
    p.result, p.result_sim, p.clearance["result"] = p.candidate, sims[1], clear
    p.wrong = _wrong(p, cand_problems + [f"{k} limit broken" for k in broken_limits(p.candidate)], share)
    if p.wrong:
        p.success, p.reason = False, "the on-board decision was wrong: " + p.wrong


def _one(sc: Scenario, baseline: TrajectoryRecord, plan_s: float, problem: str, ev: IDModelEvaluator, options: Options,
         share: float, max_evaluations: int, push: dict | None = None) -> Pass:
    """Steps 2 and 3 of the module docstring for one planned manoeuvre (``push``: :func:`_pushed`'s)."""
    twin = ev.twins[sc.gripper]
    p = Pass(sc, plan_s, baseline, baseline, component_current_A=float(ev.params["battery.component_current"]), push=push)
    if baseline is None:  # the planner found no trajectory to time-scale
        p.success, p.reason, p.note = False, problem or "no planned trajectory", "nothing to optimise"
        return p
    commanded = checker_for(sc, twin).path(baseline).problems(sc.avoidance.clearance, "commanded") if sc.obstacles else []
    base_problems = ([problem] if problem else []) + [f"{k} limit broken" for k in broken_limits(baseline)] + commanded
    if not base_problems:
        _optimise_on_board(p, ev, share, max_evaluations)
    _measure(p, twin, options, share, base_problems)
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
    passes = [_one(sc, rec, plan_s, problem, ev, opts, share, max_evaluations, push) for sc, rec, plan_s, problem, push in _planned(scenario, twins)]
    return OnlineResult(passes, scenario.avoidance.mode)
