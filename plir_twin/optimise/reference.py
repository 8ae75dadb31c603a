"""The feasible reference J_ref an optimiser's result is judged against (issue 28 item 3).

Guarded ITO (:func:`plir_twin.optimise.intervals.optimise`) where its result is feasible: no limit broken, the
clearance kept on the commanded and (closed loop) simulated paths. Where it is not (clamp.toml: every timing of its
waypoints drives the front arm into the clamp), ITO on the nearest waypoints that keep the clearance: the intermediate
waypoints pushed out along the clearance gradient, ``W(s) = W + s g / |g|``, g the central-difference gradient (step
:data:`GRADIENT_STEP_M`) of the commanded path's clearance (the robot's real shape against the boxes, ID model) with
respect to the intermediate waypoints' coordinates at ITO's interval times, s the first of :data:`PUSHES_M` whose ITO
result is feasible, then halved towards the last infeasible push :data:`BISECTIONS` times (the nearest found).
Detail: docs/optimisation.md#targets-restated-optimiseboundpy-optimisereferencepy.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise import intervals
from plir_twin.optimise.guard import Constraint
from plir_twin.sim.evaluator import IDModelEvaluator, twin_of
from plir_twin.sim.solver import command_at

#: Central-difference step of the clearance gradient (m): larger than the path's 15 ms sampling noise in the distance.
GRADIENT_STEP_M = 0.002
#: The push distances tried in turn (m, of all intermediate waypoints together along the unit gradient).
PUSHES_M = (0.01, 0.02, 0.03, 0.05, 0.08)
#: Halvings of the bracket between the last infeasible and the first feasible push.
BISECTIONS = 2


@dataclass
class Reference:
    """J_ref and where it comes from. ``kind``: ``ito`` (guarded ITO on the scenario's waypoints) or ``pushed`` (ITO on
    the pushed waypoints); ``push_m`` the push s (m, 0 for ``ito``); ``waypoints`` (n + 1, 3) m; ``ito`` the result."""

    kind: str
    charge_C: float
    feasible: bool
    success: bool
    reason: str
    push_m: float
    waypoints: list
    interval_times_s: list
    clearance: dict
    ito: object = field(repr=False)
    tried: list = field(default_factory=list)  # [(push_m, feasible, J_C)] in the order tried
    evaluations: int = 0

    def as_dict(self) -> dict:
        return {"kind": self.kind, "J_C": self.charge_C, "feasible": self.feasible, "success": self.success, "reason": self.reason,
                "push_m": self.push_m, "waypoints": self.waypoints, "interval_times_s": self.interval_times_s, "clearance": self.clearance,
                "tried": self.tried, "evaluations": self.evaluations}


def clearance_gradient(scenario, ev, interval_times, step_m: float = GRADIENT_STEP_M) -> np.ndarray:
    """d(commanded clearance)/d(intermediate waypoint coordinates), (n - 1, 3) (m/m), at ``interval_times`` (s)."""
    idm = IDModelEvaluator(getattr(ev, "twins", ev.params))
    con = Constraint(scenario, idm)
    tw = twin_of(idm, scenario.gripper)
    w0 = np.asarray(scenario.waypoints, float)

    def dist(w) -> float:
        rec = idm.evaluate(command_at(replace(scenario, waypoints=w), interval_times, tw))
        return float(con.measure(rec)["commanded"].obstacles.distance_m)

    g = np.zeros_like(w0)
    for i in range(1, len(w0) - 1):
        for k in range(3):
            e = np.zeros_like(w0)
            e[i, k] = step_m
            g[i, k] = (dist(w0 + e) - dist(w0 - e)) / (2.0 * step_m)
    return g[1:-1]


def _result(kind: str, sc, ito, push: float, tried: list, evaluations: int) -> Reference:
    return Reference(kind=kind, charge_C=float(ito.record.charge_C), feasible=bool(ito.best.feasible), success=bool(ito.success),
                     reason=ito.reason, push_m=float(push), waypoints=np.asarray(sc.waypoints, float).tolist(), interval_times_s=list(ito.x),
                     clearance=ito.best.clearance_json(), ito=ito, tried=tried, evaluations=evaluations)


def least_push(scenario, g: np.ndarray, attempt):
    """The least push s of :data:`PUSHES_M`, then :data:`BISECTIONS` halvings, at which ``attempt(sc)`` (``sc``: the
    scenario with its intermediate waypoints moved by s along ``g``'s unit direction, (n - 1, 3)) returns a result
    whose first item is true: (s, sc, result, tried) with ``tried`` the [(s, result)] in order, or None where no push
    of :data:`PUSHES_M` did (``attempt`` returns None for a push it cannot try, e.g. a waypoint out of reach)."""
    d = np.zeros((len(scenario.waypoints), 3))
    d[1:-1] = g / float(np.linalg.norm(g))
    w0 = np.asarray(scenario.waypoints, float)
    tried, last_bad, found = [], 0.0, None

    def run(s: float):
        sc = replace(scenario, waypoints=w0 + s * d)
        r = attempt(sc)
        tried.append((float(s), r))
        return sc, r

    for s in PUSHES_M:
        sc, r = run(s)
        if r is not None and r[0]:
            found = (s, sc, r)
            break
        last_bad = s
    if found is None:
        return None, tried
    lo, (hi, sc, r) = last_bad, found
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        sc_m, r_m = run(mid)
        if r_m is not None and r_m[0]:
            hi, sc, r = mid, sc_m, r_m
        else:
            lo = mid
    return (hi, sc, r), tried


def feasible_reference(scenario, ev, ito=None) -> Reference:
    """J_ref of ``scenario`` on evaluator ``ev`` (module docstring); ``ito``: its guarded ITO result where already run."""
    ito = intervals.optimise(scenario, "ito", ev) if ito is None else ito
    if ito.best.feasible or not scenario.obstacles:
        return _result("ito", scenario, ito, 0.0, [], ito.evaluations)
    g = clearance_gradient(scenario, ev, ito.x)
    if float(np.linalg.norm(g)) == 0.0:  # no direction raises the clearance: ITO's result is the reference, infeasible, and says so
        return _result("ito", scenario, ito, 0.0, [], ito.evaluations)

    def attempt(sc):
        try:
            r = intervals.optimise(sc, "ito", ev)
        except ScenarioError:  # a pushed waypoint out of reach: no reference there
            return None
        return bool(r.best.feasible), r

    found, tried_runs = least_push(scenario, g, attempt)
    tried = [(s, False, None) if r is None else (s, r[0], float(r[1].record.charge_C)) for s, r in tried_runs]
    evaluations = ito.evaluations + sum(r[1].evaluations for _, r in tried_runs if r is not None)
    if found is None:  # no push kept the clearance: ITO's own result, infeasible, is the reference and says so
        ref = _result("ito", scenario, ito, 0.0, tried, evaluations)
        ref.reason = f"no push up to {PUSHES_M[-1] * 1000:.0f} mm kept the clearance; {ito.reason}"
        return ref
    hi, sc, (_, r) = found
    return _result("pushed", sc, r, hi, tried, evaluations)
