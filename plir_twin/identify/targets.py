"""The dissertation's ID-model targets (read from the targets file) and their evaluation on the twin's ID model.

The cases, targets and the optima's locations are ``experiments/targets/dissertation.toml`` (shipped as
``plir_twin/data/targets/``; :func:`plir_twin.resources.targets_path`). A case is evaluated exactly as
``experiments/chapter4.py`` evaluates it, in mode ``"solve"`` (the solver's numbers) or ``"smooth"`` (the same
quantities made differentiable in the parameters, for the fit); docs/identification.md, "Calibration", has the detail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq

from plir_twin.exceptions import EvaluationError, PlirError
from plir_twin.io import read_toml
from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.resources import data_path, targets_path
from plir_twin.scenario import Scenario, load
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.solver import id_model, solve
from plir_twin.trajectory.spline import KAPPA_S, fit, scale_time, waypoint_times

SCENARIOS = data_path("scenarios")
#: Smooth-mode IK tolerance (m) and iteration cap.
SMOOTH_IK_TOLERANCE_M = 1e-10
SMOOTH_IK_ITERATIONS = 2000


@dataclass(frozen=True)
class Case:
    """One trajectory the dissertation reports numbers for."""

    key: str
    scenario: str  # file under experiments/scenarios
    method: str  # "tro": unscaled ratios r', time-scaled; "ito": interval times r, not scaled
    r: tuple[float, ...]
    source: str


@dataclass(frozen=True)
class Target:
    """A number the dissertation reports. ``other`` empty: the value of ``quantity`` in ``case``, residual
    twin / dissertation - 1. ``other`` a case key: a location target, "``case``'s ``quantity`` is not above
    ``other``'s" (the dissertation's optimum lies at ``case``), residual max(0, Q(case) - Q(other)) / Q(case)
    and ``value`` 0; the twin value reported is Q(case) - Q(other) (negative or 0 when it holds)."""

    key: str
    case: str
    quantity: str  # "charge_C" (J), "duration_s" (trajectory time), "cost_C" (J^P)
    value: float
    label: str
    source: str
    other: str = ""

    @property
    def is_location(self) -> bool:
        return bool(self.other)


def read_targets(path=None) -> dict:
    """The targets file (default: the packaged ``dissertation.toml``) as parsed TOML; an unreadable one is an
    :class:`~plir_twin.exceptions.EvaluationError` naming the file."""
    return read_toml(path or targets_path(), "targets", EvaluationError)


#: The packaged targets file, parsed once (the experiments read their tables from here too).
TARGETS_FILE: dict = read_targets()


def _cases() -> tuple[Case, ...]:
    return tuple(Case(c["key"], c["scenario"], c["method"], tuple(float(v) for v in c["r"]), c["source"]) for c in TARGETS_FILE["case"])


def _targets() -> tuple[Target, ...]:
    return tuple(Target(t["key"], t["case"], t["quantity"], float(t["value"]), t["label"], t["source"]) for t in TARGETS_FILE["target"])


_LOCATION = TARGETS_FILE["location"]
CASES: tuple[Case, ...] = _cases()
TARGETS: tuple[Target, ...] = _targets()
#: Half-width (s) of the TRO location bracket: J at the dissertation's r'_0 not above J at r'_0 -/+ this.
TRO_BRACKET_S = float(_LOCATION["tro_bracket_s"])
#: Step (s) of the ITO grid (Section 4.2.1: 0.1 s) whose points round [1.3, 0.6] s bracket its minimum.
ITO_GRID_STEP_S = float(_LOCATION["ito_grid_step_s"])
#: How far (grid steps) the ITO bracket reaches along the limit boundary (one interval shorter, the other longer): with
#: only the eight neighbours the fit left J^P at [1.1, 0.7] s 0.06 C below J^P at [1.3, 0.6] s (measured on the grid).
ITO_ALONG_BOUNDARY_STEPS = int(_LOCATION["ito_along_boundary_steps"])
#: The dissertation's optima: TRO r'_0 of trajectories 1 and 2 (s), the ITO grid minimum r (s).
TRO_OPTIMA_S = {"1": float(_LOCATION["tro1_optimum_r0_s"]), "2": float(_LOCATION["tro2_optimum_r0_s"])}
TRO_OPTIMA_SOURCES = {"1": _LOCATION["tro1_source"], "2": _LOCATION["tro2_source"]}
ITO_MINIMUM_R_S = tuple(float(v) for v in _LOCATION["ito_minimum_r_s"])
ITO_MINIMUM_SOURCE = _LOCATION["ito_source"]


def _tro_bracket(key: str, r0: float, source: str) -> tuple[Case, ...]:
    return tuple(
        Case(f"{key}_{side}", f"tro_trajectory_{key[3]}.toml", "tro", (round(r0 + d, 6), round(0.1 - r0 - d, 6)),
             f"{source}: r'_0 {d * 1000:+.0f} ms from the optimum")
        for side, d in (("left", -TRO_BRACKET_S), ("right", TRO_BRACKET_S))
    )




def _ito_neighbours(r=ITO_MINIMUM_R_S, step=ITO_GRID_STEP_S, reach: int = ITO_ALONG_BOUNDARY_STEPS) -> tuple[Case, ...]:
    """The eight grid neighbours of ``r``, then the grid points up to ``reach`` steps away with one interval shorter
    and the other longer (where a limit boundary that slopes down from short r_0 to short r_1 has its other cheap points)."""
    steps = [(d0, d1) for d0 in (-1, 0, 1) for d1 in (-1, 0, 1) if d0 or d1]
    steps += [(s0 * a, -s0 * b) for s0 in (-1, 1) for a in range(1, reach + 1) for b in range(1, reach + 1) if max(a, b) > 1]
    out = []
    for d0, d1 in steps:
        rr = (round(r[0] + d0 * step, 6), round(r[1] + d1 * step, 6))
        out.append(Case(f"ito1_id_n{d0:+d}{d1:+d}", "tro_trajectory_1.toml", "ito", rr,
                        f"Section 4.2.1.1: grid point r = [{rr[0]:.1f}, {rr[1]:.1f}] s near the minimum"))
    return tuple(out)




#: The neighbours that bracket the dissertation's optima (the location targets' ``other`` cases).
LOCATION_CASES: tuple[Case, ...] = (
    _tro_bracket("tro1_opt", TRO_OPTIMA_S["1"], TRO_OPTIMA_SOURCES["1"])
    + _tro_bracket("tro2_opt", TRO_OPTIMA_S["2"], TRO_OPTIMA_SOURCES["2"])
    + _ito_neighbours()
)


def _location_targets() -> tuple[Target, ...]:
    out = []
    for c in LOCATION_CASES:
        if c.key.startswith("tro"):
            centre = c.key.rsplit("_", 1)[0]
            k = centre[3]
            r0 = TRO_OPTIMA_S[k]
            out.append(Target(f"{c.key}_min", centre, "charge_C", 0.0,
                              f"trajectory {k}: J at r'_0 = {r0:.3f} s not above J at r'_0 = {c.r[0]:.3f} s [C]",
                              TRO_OPTIMA_SOURCES[k], other=c.key))
        else:
            r = ITO_MINIMUM_R_S
            out.append(Target(f"{c.key}_min", "ito1_id_min", "cost_C", 0.0,
                              f"trajectory 1: J^P at r = [{r[0]:.1f}, {r[1]:.1f}] s not above J^P at r = [{c.r[0]:.1f}, {c.r[1]:.1f}] s [C]",
                              ITO_MINIMUM_SOURCE, other=c.key))
    return tuple(out)


#: Where the dissertation's optima lie (Sections 4.1.1, 4.2.1.1): the TRO optimum r'_0 = 0.065 s (trajectory 1)
#: and 0.035 s (trajectory 2), J there not above J 5 ms either side (J(r'_0) is unimodal, so its minimum then lies
#: within 5 ms: Figures 4.1, 4.2 and the twin's curves); the ITO grid minimum at r = [1.3, 0.6] s, J^P there not
#: above J^P at its eight 0.1 s grid neighbours nor at the grid points up to 0.2 s away along the limit boundary (one
#: interval shorter, the other longer: :data:`ITO_ALONG_BOUNDARY_STEPS`). Each is a hinge, max(0, Q(centre) - Q(neighbour)) / Q(centre): zero
#: when it holds, a smooth one-sided slope otherwise, which least squares can use. The twin's TRO curve has a kink
#: at its minimum (the binding joint or leg changes there), so "dJ/dr'_0 = 0" would not hold even at its own optimum.
LOCATION_TARGETS: tuple[Target, ...] = _location_targets()
#: Everything the fit uses by default: the values and the locations.
FIT_TARGETS: tuple[Target, ...] = TARGETS + LOCATION_TARGETS
FIT_CASES: tuple[Case, ...] = CASES + LOCATION_CASES
#: The recommended fit's weights: trajectory 2's charges and times are reported, not fitted. Measured
#: (experiments/calibrate_thesis.py): at the TRO optima the twin's trajectory 1 and 2 take the same time within 7%
#: and cost the same within 8% over a 0.05 m grid of arm lengths 0.25-0.6 m and core lengths 0.2-0.6 m and five mass
#: splits (0.2-4 kg per part), while the dissertation's
#: take 1.85 s and 1.07 s and cost 2.08 C and 1.43 C (ratio 1.45; its 10% tolerances need at least 1.19): no parameter
#: set meets both, and fitting both leaves trajectory 1's optimum and Table 4.2's minimum where neither lies.
#: The ITO bracket's points along the boundary (beyond the eight neighbours) are reported with weight 0 too: fitted at
#: weight 10 they stall the trust region on J^P's penalty kink (measured: with the points up to 0.3 s the fit from the
#: eight-neighbour estimate stopped after 21 evaluations without moving; with those up to 0.2 s the one from the bounds'
#: middle ended at weighted residual 0.52 against 0.077), so they show where a lower grid point remains instead.
_LOCATION_R = {c.key: c.r for c in LOCATION_CASES}
ALONG_BOUNDARY_KEYS: tuple = tuple(
    t.key for t in LOCATION_TARGETS
    if t.case == "ito1_id_min" and max(abs(a - b) for a, b in zip(_LOCATION_R[t.other], ITO_MINIMUM_R_S)) > ITO_GRID_STEP_S + 1e-9
)
RECOMMENDED_WEIGHTS: dict = {**{t.key: 0.0 for t in TARGETS if t.case.startswith("tro2")}, **{k: 0.0 for k in ALONG_BOUNDARY_KEYS}}
#: The recommended fit's location weight: at 1 the charge and time targets outweigh the hinges and the fit ends with
#: J^P at [1.2, 0.6] s 4% below J^P at [1.3, 0.6] s (measured); at 10 every location target holds.
RECOMMENDED_LOCATION_WEIGHT = 10.0


@dataclass
class CaseResult:
    charge_C: float
    cost_C: float
    duration_s: float
    binding_limit: str
    limit_ratio: dict
    interval_times_s: list[float]
    peak_battery_current_A: float


def _scenario(name: str) -> Scenario:
    """A bundled scenario (read each time: a few hundred microseconds against the solve it feeds)."""
    return load(SCENARIOS / name)


def _tight_waypoints(idm, scenario: Scenario) -> np.ndarray:
    """IK of every waypoint as :func:`plir_twin.sim.solver.waypoint_angles` (same starts), converged tightly."""
    out, q = [], None
    for w in np.asarray(scenario.waypoints, float):
        r = idm.kin.ik(w, start=q, tolerance_m=SMOOTH_IK_TOLERANCE_M, max_iterations=SMOOTH_IK_ITERATIONS)
        q = r.q
        out.append(q)
    return np.array(out)


def _exact_scaling(idm, base, s0: float) -> tuple[float, dict]:
    """The time-scaling factor s (duration = s kappa) at which the binding limit ratio is exactly 1."""

    def g(s):
        return max(idm.evaluate(scale_time(base, 1.0 / s))["ratio"].values()) - 1.0

    hi = s0
    g_hi = g(hi)
    while g_hi > 0.0:  # the solver's result is feasible; guard anyway
        hi *= 1.02
        g_hi = g(hi)
    lo = hi * 0.97
    g_lo = g(lo)
    for _ in range(60):
        if g_lo > 0.0:
            break
        hi, lo = lo, lo * 0.97
        g_lo = g(lo)
    else:
        raise EvaluationError("no infeasible time scale below the solver's: the limit ratio does not fall with time")
    s = brentq(g, lo, hi, xtol=1e-12, rtol=1e-12, maxiter=200)
    return s, idm.evaluate(scale_time(base, 1.0 / s))


def evaluate_case(case: Case, params: Params, mode: str = "solve") -> CaseResult:
    """One case's J, J^P and trajectory time on the ID model; ``mode`` "solve" or "smooth"."""
    if mode not in ("solve", "smooth"):
        raise EvaluationError(f"case {case.key}: mode must be 'solve' or 'smooth', got {mode!r}")
    sc = _scenario(case.scenario)
    twin = Twin(params, sc.gripper)  # one Twin for the case: its models compiled once
    q_wp = None
    if mode == "smooth":
        q_wp = _tight_waypoints(id_model(twin), sc)
    if case.method == "tro":
        rec = solve(sc, twin, unscaled_intervals=np.array(case.r), waypoint_q=q_wp)
    else:
        rec = solve(replace(sc, interval_times=tuple(case.r)), twin, waypoint_q=q_wp)
    if mode == "smooth" and case.method == "tro":
        idm = id_model(twin)
        t_unscaled = waypoint_times(case.r)
        base = fit(t_unscaled, rec.waypoint_theta[:, 1:], sc.degree, sc.fit)
        s, ev = _exact_scaling(idm, base, rec.time_scale)
        ratios = ev["ratio"]
        return CaseResult(
            charge_C=float(ev["charge_C"]),
            cost_C=float(ev["charge_penalised_C"]),
            duration_s=float(s * KAPPA_S),
            binding_limit=max(LIMITS, key=lambda k: ratios[k]),
            limit_ratio=dict(ratios),
            interval_times_s=(np.asarray(case.r) * s).tolist(),
            peak_battery_current_A=float(np.max(ev["battery_current"])),
        )
    return CaseResult(
        charge_C=float(rec.charge_C),
        cost_C=float(rec.charge_penalised_C),
        duration_s=float(rec.duration_s),
        binding_limit=rec.binding_limit,
        limit_ratio=dict(rec.limit_ratio),
        interval_times_s=rec.interval_times_s.tolist(),
        peak_battery_current_A=float(np.max(rec.battery_current)),
    )


@dataclass
class TargetEvaluation:
    values: dict  # target key -> twin value
    relative_errors: dict  # target key -> twin / dissertation - 1
    cases: dict  # case key -> CaseResult
    residual_norm: float  # Euclidean norm of the relative errors

    @property
    def rms_relative_error(self) -> float:
        return self.residual_norm / math.sqrt(len(self.values))


def evaluate_targets(params: Params, mode: str = "solve", targets=TARGETS, cases=FIT_CASES) -> TargetEvaluation:
    """Every target's twin value and relative error (a location target's: its hinge residual) for ``params``;
    raises on an unreachable geometry."""
    by_key = {c.key: c for c in cases}
    needed = [k for k in dict.fromkeys(c for t in targets for c in (t.case, t.other) if c)]
    try:
        res = {k: evaluate_case(by_key[k], params, mode) for k in needed}
    except PlirError as exc:
        raise EvaluationError(f"{params!r}: {exc}") from exc
    values, errors = {}, {}
    for t in targets:
        v = getattr(res[t.case], t.quantity)
        if t.is_location:
            excess = v - getattr(res[t.other], t.quantity)
            values[t.key] = excess
            errors[t.key] = max(excess, 0.0) / v
        else:
            values[t.key] = v
            errors[t.key] = v / t.value - 1.0
    norm = float(np.linalg.norm(list(errors.values())))
    return TargetEvaluation(values, errors, res, norm)

