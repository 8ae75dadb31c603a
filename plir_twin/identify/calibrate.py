"""Calibration of the twin's unknown parameters against the dissertation's published ID-model numbers.

The dissertation does not give the robot's link lengths, masses, supply voltage or battery peak
current; the twin's defaults for them are chosen (``models/README.md``). Its ID model, though,
produced numbers that depend on exactly those parameters: the equal-interval and TRO-optimal
charges and trajectory times of Section 4.1 and the ITO global minimum of Table 4.2. This module
fits the unknowns so that the twin's ID model reproduces them.

Targets (:data:`TARGETS`), each evaluated exactly as ``experiments/chapter4.py`` evaluates it:

* TRO (Section 4.1.3): ``solve(scenario, params, unscaled_intervals=[r'_0, kappa - r'_0])``, the
  trajectory time-scaled to the limits; J and the trajectory time. r'_0 = 0.05 s is the
  equal-interval (non-optimised) case, 0.065 s / 0.035 s the optimum the dissertation found.
* ITO (Section 4.2.1.1, Table 4.2): trajectory 1 at the interval times r = [1.3, 0.6] s, not
  scaled; J^P (eq. 4.3), the cost the dissertation's grid minimised.

Two ways of evaluating them (``mode``):

* ``"solve"``: literally the solver's numbers (IK to its 1 mm tolerance, time scaling stopping
  once the binding limit is within 2% of its limit, Section 2.3.4). This is what the twin reports.
* ``"smooth"``: the same quantities made differentiable in the parameters, for the fit: IK
  converged to 1e-10 m from the same starts, and the time-scaling factor refined (Brent's method)
  until the binding limit ratio is 1 to about 1e-12. The solver's 2% band and 1 mm IK tolerance would
  otherwise make the residual a staircase that finite-difference Jacobians cannot see through.
  The two modes differ by at most the 2% band in the trajectory times.

Fit (:func:`calibrate`): ``scipy.optimize.least_squares`` (trust-region reflective) on the
relative errors ``twin / dissertation - 1`` of every target (mode "smooth"), over the logarithms
of the parameters (a step is a relative change; the bounds are positive), bounded to physically
plausible ranges (:data:`PARAMETERS`), with forward-difference Jacobians of step
:data:`DIFF_STEP`, plus a weak prior (weight :data:`PRIOR_WEIGHT`) pulling each log-parameter to its
base value (the defaults) so that the combinations the targets do not determine stay there instead
of drifting. Deterministic: the same start gives the same evaluations. A parameter set the twin cannot
evaluate (a waypoint out of reach, incompatible geometry, limits that cannot be met) gets a residual
of :data:`FAILURE_RESIDUAL` on every target, which the trust region rejects.

Identifiability (:func:`identifiability`): the singular values and right singular vectors of the
targets' Jacobian with respect to the log-parameters at the estimate; see that function for what
is called "not identifiable" and for the linearised uncertainty it reports.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import brentq, least_squares

from plir_twin.exceptions import EvaluationError, PlirError
from plir_twin.params import ACTUATORS, Params, overlay_text
from plir_twin.resources import data_path
from plir_twin.scenario import Scenario, load
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.solver import id_model, solve
from plir_twin.trajectory.spline import KAPPA_S, fit, scale_time, waypoint_times

SCENARIOS = data_path("scenarios")

#: Residual of every target for a parameter set the twin cannot evaluate (unreachable waypoints ...).
FAILURE_RESIDUAL = 10.0
#: Forward-difference step of the Jacobian (scipy: relative to max(1, |log parameter|), a 0.1-0.3% change).
DIFF_STEP = 1e-3
#: Singular values (of d relative-error / d log-parameter) below this mark an undetermined direction:
#: a 10% change along it moves the targets by less than 0.1% in norm.
IDENTIFIABLE_SV = 1e-2
#: Weight of the weak prior pulling each log-parameter to its base value (see :func:`calibrate`).
PRIOR_WEIGHT = 1e-2
#: Weight of the location targets' hinge residuals against the values' relative errors (see :func:`calibrate`).
LOCATION_WEIGHT = 1.0
#: Smooth-mode IK tolerance (m) and iteration cap.
SMOOTH_IK_TOLERANCE_M = 1e-10
SMOOTH_IK_ITERATIONS = 2000


# --------------------------------------------------------------------------- targets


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


CASES: tuple[Case, ...] = (
    Case("tro1_equal", "tro_trajectory_1.toml", "tro", (0.05, 0.05), "Section 4.1.3.1 (non-optimised, r'_0 = 0.05 s)"),
    Case("tro1_opt", "tro_trajectory_1.toml", "tro", (0.065, 0.035), "Sections 4.1.1.1, 4.1.3.1, Table 4.1 (TRO optimum r'_0 = 0.065 s)"),
    Case("tro2_equal", "tro_trajectory_2.toml", "tro", (0.05, 0.05), "Section 4.1.3.2 (non-optimised, r'_0 = 0.05 s)"),
    Case("tro2_opt", "tro_trajectory_2.toml", "tro", (0.035, 0.065), "Sections 4.1.1.2, 4.1.3.2 (TRO optimum r'_0 = 0.035 s)"),
    Case("ito1_id_min", "tro_trajectory_1.toml", "ito", (1.3, 0.6), "Section 4.2.1.1, Table 4.2 (ID-model ITO global minimum, r = [1.3, 0.6] s)"),
)

#: Half-width (s) of the TRO location bracket: J at the dissertation's r'_0 not above J at r'_0 -/+ this.
TRO_BRACKET_S = 0.005
#: Step (s) of the ITO grid (Section 4.2.1: 0.1 s) whose points round [1.3, 0.6] s bracket its minimum.
ITO_GRID_STEP_S = 0.1
#: How far (grid steps) the ITO bracket reaches along the limit boundary (one interval shorter, the other longer): with
#: only the eight neighbours the fit left J^P at [1.1, 0.7] s 0.06 C below J^P at [1.3, 0.6] s (measured on the grid).
ITO_ALONG_BOUNDARY_STEPS = 2


def _tro_bracket(key: str, r0: float, source: str) -> tuple[Case, ...]:
    return tuple(
        Case(f"{key}_{side}", f"tro_trajectory_{key[3]}.toml", "tro", (round(r0 + d, 6), round(0.1 - r0 - d, 6)),
             f"{source}: r'_0 {d * 1000:+.0f} ms from the optimum")
        for side, d in (("left", -TRO_BRACKET_S), ("right", TRO_BRACKET_S))
    )


def _ito_neighbours(r=(1.3, 0.6), step=ITO_GRID_STEP_S, reach: int = ITO_ALONG_BOUNDARY_STEPS) -> tuple[Case, ...]:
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
    _tro_bracket("tro1_opt", 0.065, "Section 4.1.1.1")
    + _tro_bracket("tro2_opt", 0.035, "Section 4.1.1.2")
    + _ito_neighbours()
)

TARGETS: tuple[Target, ...] = (
    Target("tro1_equal_J", "tro1_equal", "charge_C", 2.52, "trajectory 1, r'_0 = 0.05 s: J [C]", "Section 4.1.3.1"),
    Target("tro1_equal_T", "tro1_equal", "duration_s", 1.98, "trajectory 1, r'_0 = 0.05 s: time [s]", "Section 4.1.3.1"),
    Target("tro1_opt_J", "tro1_opt", "charge_C", 2.08, "trajectory 1, r'_0 = 0.065 s: J [C]", "Sections 4.1.1.1, 4.1.3.1, Table 4.1"),
    Target("tro1_opt_T", "tro1_opt", "duration_s", 1.85, "trajectory 1, r'_0 = 0.065 s: time [s]", "Section 4.1.3.1, Table 4.1"),
    Target("tro2_equal_J", "tro2_equal", "charge_C", 1.74, "trajectory 2, r'_0 = 0.05 s: J [C]", "Section 4.1.3.2"),
    Target("tro2_equal_T", "tro2_equal", "duration_s", 1.42, "trajectory 2, r'_0 = 0.05 s: time [s]", "Section 4.1.3.2"),
    Target("tro2_opt_J", "tro2_opt", "charge_C", 1.43, "trajectory 2, r'_0 = 0.035 s: J [C]", "Sections 4.1.1.2, 4.1.3.2"),
    Target("tro2_opt_T", "tro2_opt", "duration_s", 1.07, "trajectory 2, r'_0 = 0.035 s: time [s]", "Section 4.1.3.2"),
    Target("ito1_id_min_JP", "ito1_id_min", "cost_C", 2.10, "trajectory 1, r = [1.3, 0.6] s: J^P [C]", "Section 4.2.1.1, Table 4.2"),
)


def _location_targets() -> tuple[Target, ...]:
    out = []
    for c in LOCATION_CASES:
        if c.key.startswith("tro"):
            centre = c.key.rsplit("_", 1)[0]
            k = centre[3]
            r0 = 0.065 if k == "1" else 0.035
            out.append(Target(f"{c.key}_min", centre, "charge_C", 0.0,
                              f"trajectory {k}: J at r'_0 = {r0:.3f} s not above J at r'_0 = {c.r[0]:.3f} s [C]",
                              "Section 4.1.1.1" if k == "1" else "Section 4.1.1.2", other=c.key))
        else:
            out.append(Target(f"{c.key}_min", "ito1_id_min", "cost_C", 0.0,
                              f"trajectory 1: J^P at r = [1.3, 0.6] s not above J^P at r = [{c.r[0]:.1f}, {c.r[1]:.1f}] s [C]",
                              "Section 4.2.1.1, Table 4.2", other=c.key))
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
    if t.case == "ito1_id_min" and max(abs(a - b) for a, b in zip(_LOCATION_R[t.other], (1.3, 0.6))) > ITO_GRID_STEP_S + 1e-9
)
RECOMMENDED_WEIGHTS: dict = {**{t.key: 0.0 for t in TARGETS if t.case.startswith("tro2")}, **{k: 0.0 for k in ALONG_BOUNDARY_KEYS}}
#: The recommended fit's location weight: at 1 the charge and time targets outweigh the hinges and the fit ends with
#: J^P at [1.2, 0.6] s 4% below J^P at [1.3, 0.6] s (measured); at 10 every location target holds.
RECOMMENDED_LOCATION_WEIGHT = 10.0


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Parameter:
    """A fitted quantity: one or more twin parameters driven by one value, with bounds.

    ``scale=False``: every name gets the value. ``scale=True``: the value is a factor and every
    name gets its value in the base parameter set times it (their proportions are kept).
    """

    key: str
    names: tuple[str, ...]
    lower: float
    upper: float
    unit: str
    note: str = ""
    scale: bool = False


#: Supply voltage: one V_max for all four actuators (Section 2.3.4.2 speaks of "the" supply).
VOLTAGE_NAMES = tuple(f"{a}.supply_voltage" for a in ACTUATORS)
MASS_NAMES = ("mass.gripper", "mass.arm", "mass.core")
#: Plausibility bounds (m, kg, V, A) of the individual parameters.
LENGTH_BOUNDS = (0.2, 0.6)
MASS_BOUNDS = (0.2, 5.0)

#: Every unknown the issue names, one value each (V_max shared): the identifiability analysis.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("geometry.arm_length", ("geometry.arm_length",), *LENGTH_BOUNDS, "m"),
    Parameter("geometry.core_length", ("geometry.core_length",), *LENGTH_BOUNDS, "m"),
    Parameter("geometry.core_drop", ("geometry.core_drop",), 0.005, 0.15, "m"),
    Parameter("geometry.gripper_com_drop", ("geometry.gripper_com_drop",), 0.005, 0.1, "m"),
    Parameter("mass.gripper", ("mass.gripper",), *MASS_BOUNDS, "kg"),
    Parameter("mass.arm", ("mass.arm",), *MASS_BOUNDS, "kg"),
    Parameter("mass.core", ("mass.core",), *MASS_BOUNDS, "kg"),
    Parameter("supply_voltage", VOLTAGE_NAMES, 6.0, 24.0, "V", "V_max, shared by the four actuators"),
    Parameter("battery.peak_current", ("battery.peak_current",), 2.0, 30.0, "A"),
)


def mass_scale(base: Params) -> Parameter:
    """One factor on all three masses (their chosen proportions kept), bounded so each stays in MASS_BOUNDS."""
    m = [base[n] for n in MASS_NAMES]
    return Parameter(
        "mass.scale", MASS_NAMES, MASS_BOUNDS[0] / min(m), MASS_BOUNDS[1] / max(m), "-",
        "factor on mass.gripper, mass.arm, mass.core (proportions of the base kept)", scale=True,
    )


def determined_parameters() -> tuple[Parameter, ...]:
    """The full set less what the targets cannot see at all: the two centre-of-mass drops (they only
    tilt the robot about the line) and I_peak (the current limit never binds: any I_peak above the
    trajectories' peak battery current gives the same targets). Those stay at their defaults."""
    drop = {"geometry.core_drop", "geometry.gripper_com_drop", "battery.peak_current"}
    return tuple(p for p in PARAMETERS if p.key not in drop)


def parameter_values(params: Params, parameters=PARAMETERS, base: Params | None = None) -> np.ndarray:
    """The fitted quantities' values in ``params`` (a scale: relative to ``base``, default the defaults)."""
    b = base if base is not None else Params()
    return np.array([params[p.names[0]] / b[p.names[0]] if p.scale else params[p.names[0]] for p in parameters])


def with_values(base: Params, values, parameters=PARAMETERS, source: str = "calibrate") -> Params:
    """``base`` with each fitted quantity set (all of a quantity's names get its value, or base x factor)."""
    new = {}
    for p, v in zip(parameters, values):
        for n in p.names:
            new[n] = float(v) * base[n] if p.scale else float(v)
    return base.replace(new, source=source)


# --------------------------------------------------------------------------- evaluation


@dataclass
class CaseResult:
    charge_C: float
    cost_C: float
    duration_s: float
    binding_limit: str
    limit_ratio: dict
    interval_times_s: list[float]
    peak_battery_current_A: float


@functools.lru_cache(maxsize=None)
def _scenario(name: str) -> Scenario:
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
    q_wp = None
    if mode == "smooth":
        q_wp = _tight_waypoints(id_model(params, sc.gripper), sc)
    if case.method == "tro":
        rec = solve(sc, params, unscaled_intervals=np.array(case.r), waypoint_q=q_wp)
    else:
        rec = solve(replace(sc, interval_times=tuple(case.r)), params, waypoint_q=q_wp)
    if mode == "smooth" and case.method == "tro":
        idm = id_model(params, sc.gripper)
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


# --------------------------------------------------------------------------- fit


@dataclass
class Identifiability:
    """What the targets determine, from the SVD of J = d(relative errors) / d(log parameters)."""

    singular_values: list[float]
    directions: list[dict]  # per singular value (largest first): {parameter: component of the right singular vector}
    undetermined_share: dict  # parameter -> squared norm of its unit vector inside the undetermined directions
    identifiable: dict  # parameter -> undetermined share < 0.5
    verdict: dict  # parameter -> "determined" (share < 0.1), "partly determined" (< 0.5), "not determined"
    sigma_log: dict  # parameter -> 1-sigma of log(parameter), determined combinations only, if every target were uncertain by 1%
    sigma_log_residual: dict  # the same with the fit's own residual scatter, sqrt(RSS / (targets - determined combinations))
    condition_number: float
    at_bound: dict  # parameter -> "lower" / "upper" / "" (within 1% of a bound)
    threshold: float
    note: str


def identifiability(
    jac: np.ndarray, parameters, lower_hit=(), upper_hit=(), residual=None, target_sigma: float = 0.01
) -> Identifiability:
    """Singular values of the targets' Jacobian ``jac`` (targets x parameters, log-parameters).

    A singular value below :data:`IDENTIFIABLE_SV` is a parameter combination the targets do not
    determine (a 10% change along it moves the targets by less than 0.1%, below the dissertation's
    rounding to 0.01 C / 0.01 s); the fit's weak prior keeps such combinations at the start. A
    parameter's *undetermined share* is the squared length of its unit vector inside those
    directions: below 0.1 it is "determined", below 0.5 "partly determined", else "not determined"
    (``identifiable`` is share < 0.5). ``sigma_log``: the least-squares 1-sigma of each
    log-parameter within the determined combinations (truncated pseudo-inverse) if every target
    were uncertain by ``target_sigma`` (relative), infinite for a parameter that is not identifiable
    (its value is the prior's, not the targets'). ``sigma_log_residual``: the same scaled to the
    scatter the fit leaves, ``sqrt(RSS / dof)`` with ``residual`` the relative errors at the
    estimate and dof = targets - determined combinations (at least 1): the uncertainty the model's
    misfit implies.
    """
    names = [p.key for p in parameters]
    n = len(names)
    jac = np.asarray(jac, float)
    _, s, vt = np.linalg.svd(jac, full_matrices=True)
    sv = np.zeros(n)
    sv[: len(s)] = s
    weak = [i for i in range(n) if sv[i] < IDENTIFIABLE_SV]
    share = {names[j]: float(sum(vt[i, j] ** 2 for i in weak)) for j in range(n)}
    unit = {names[j]: math.sqrt(sum((vt[i, j] / sv[i]) ** 2 for i in range(n) if i not in weak)) for j in range(n)}
    scatter = target_sigma
    if residual is not None:
        r = np.asarray(residual, float)
        scatter = float(math.sqrt(np.sum(r**2) / max(len(r) - (n - len(weak)), 1)))
    cond = float(sv[0] / sv[-1]) if sv[-1] > 1e-12 * sv[0] else math.inf
    at_bound = {k: ("lower" if k in lower_hit else "upper" if k in upper_hit else "") for k in names}
    note = (
        f"{len(weak)} of {n} parameter combinations are not determined by the {jac.shape[0]} targets "
        f"(singular value < {IDENTIFIABLE_SV})"
    )
    return Identifiability(
        singular_values=sv.tolist(),
        directions=[{names[j]: float(vt[i, j]) for j in range(n)} for i in range(n)],
        undetermined_share=share,
        identifiable={k: share[k] < 0.5 for k in names},
        verdict={k: "determined" if share[k] < 0.1 else "partly determined" if share[k] < 0.5 else "not determined" for k in names},
        sigma_log={k: target_sigma * v if share[k] < 0.5 else math.inf for k, v in unit.items()},
        sigma_log_residual={k: scatter * v if share[k] < 0.5 else math.inf for k, v in unit.items()},
        condition_number=cond,
        at_bound=at_bound,
        threshold=IDENTIFIABLE_SV,
        note=note,
    )


@dataclass
class CalibrationResult:
    parameters: tuple[Parameter, ...]
    targets: tuple[Target, ...]
    start: dict  # parameter -> value the fit started from (a scale: factor on the base)
    base_values: dict  # parameter -> value in the base parameters (the prior's centre)
    estimate: dict  # parameter -> value
    params: Params  # the calibrated parameter set
    before: TargetEvaluation  # the base parameters (before calibration), mode "solve" (what the twin reports)
    after: TargetEvaluation
    before_smooth: TargetEvaluation  # mode "smooth" (what the fit minimised)
    after_smooth: TargetEvaluation
    identifiability: Identifiability
    jacobian_targets: list[str]  # the quantity of each Jacobian row (J where J^P's penalty is inactive)
    prior_weight: float
    evaluations: int  # residual evaluations (each: every target case solved once), Jacobians included
    failures: int  # evaluations the twin could not do (penalised)
    wall_s: float
    status: int
    message: str
    jacobian: np.ndarray = field(repr=False, default=None)
    location_weight: float = 1.0  # the weight of the location targets' hinge residuals in the fit
    weights: dict = field(default_factory=dict)  # target key -> its weight in the fit (0: reported, not fitted)

    @property
    def fit_norm(self) -> float:
        """The norm of the weighted target residuals at the estimate (smooth mode, the prior left out): what the fit minimised."""
        return float(np.linalg.norm([self.weights.get(k, 1.0) * e for k, e in self.after_smooth.relative_errors.items()]))

    @property
    def improved(self) -> bool:
        return self.after.residual_norm < self.before.residual_norm

    @property
    def peak_battery_current_A(self) -> float:
        """The largest battery current over the target cases at the estimate (I_peak must exceed it)."""
        return max(c.peak_battery_current_A for c in self.after_smooth.cases.values())

    def overlay_values(self) -> dict:
        """{twin parameter name: calibrated value} of every name the fit drives."""
        return {n: self.params[n] for p in self.parameters for n in p.names}

    def overlay(self, header: str = "") -> str:
        return overlay_text(self.overlay_values(), header=header)

    def summary(self) -> dict:
        def ev(e: TargetEvaluation) -> dict:
            return {
                "values": e.values,
                "relative_errors": e.relative_errors,
                "residual_norm": e.residual_norm,
                "rms_relative_error": e.rms_relative_error,
                "cases": {k: c.__dict__ for k, c in e.cases.items()},
            }

        ident = self.identifiability
        finite = lambda v: v if math.isfinite(v) else None  # noqa: E731  (JSON has no inf)
        return {
            "parameters": [
                {"key": p.key, "names": list(p.names), "lower": p.lower, "upper": p.upper, "unit": p.unit, "scale": p.scale, "note": p.note}
                for p in self.parameters
            ],
            "targets": [t.__dict__ for t in self.targets],
            "start": self.start,
            "base_values": self.base_values,
            "estimate": self.estimate,
            "overlay": self.overlay_values(),
            "before": ev(self.before),
            "after": ev(self.after),
            "before_smooth": ev(self.before_smooth),
            "after_smooth": ev(self.after_smooth),
            "identifiability": {
                "singular_values": ident.singular_values,
                "directions": ident.directions,
                "undetermined_share": ident.undetermined_share,
                "identifiable": ident.identifiable,
                "verdict": ident.verdict,
                "sigma_log_for_1pct_targets": {k: finite(v) for k, v in ident.sigma_log.items()},
                "sigma_log_for_fit_scatter": {k: finite(v) for k, v in ident.sigma_log_residual.items()},
                "condition_number": finite(ident.condition_number),
                "at_bound": ident.at_bound,
                "threshold": ident.threshold,
                "note": ident.note,
                "jacobian_rows": self.jacobian_targets,
                "jacobian": np.asarray(self.jacobian).tolist(),
            },
            "peak_battery_current_A": self.peak_battery_current_A,
            "prior_weight": self.prior_weight,
            "location_weight": self.location_weight,
            "fit_norm": self.fit_norm,
            "weights": self.weights,
            "evaluations": self.evaluations,
            "failures": self.failures,
            "wall_s": self.wall_s,
            "status": self.status,
            "message": self.message,
            "improved": self.improved,
        }


def _with_target_values(targets, target_values: dict) -> tuple:
    """``targets`` with the values of ``target_values`` ({target key: value}) instead of the dissertation's."""
    unknown = set(target_values) - {t.key for t in targets}
    if unknown:
        raise EvaluationError(f"calibrate: unknown target keys {sorted(unknown)} (known: {', '.join(t.key for t in targets)})")
    return tuple(replace(t, value=float(target_values[t.key])) if t.key in target_values else t for t in targets)


def _log_space(p0: Params, parameters: tuple, start: dict | None):
    """The fit's log-parameter space: bounds (lo, hi), the base values, the prior's centre and the start x0."""
    lo = np.log([p.lower for p in parameters])
    hi = np.log([p.upper for p in parameters])
    v_base = parameter_values(p0, parameters, p0)
    x_prior = np.clip(np.log(v_base), lo, hi)  # the prior's centre: the base values, whatever the start
    v0 = np.array([start.get(p.key, v) for p, v in zip(parameters, v_base)]) if start else v_base
    x0 = np.clip(np.log(v0), lo + 1e-9, hi - 1e-9)
    return lo, hi, v_base, x_prior, x0


def _target_residual_function(p0: Params, parameters: tuple, targets: tuple, cases, counter: dict):
    """The targets' relative errors (mode "smooth") as a function of the log-parameters, cached; counts the
    evaluations and failures in ``counter`` (a failed evaluation gives FAILURE_RESIDUAL for every target)."""
    caches: dict = {}

    def target_residual(x, tgs=targets) -> np.ndarray:
        key = (tuple((t.quantity, t.other) for t in tgs), tuple(np.round(x, 14)))
        if key in caches:
            return caches[key]
        counter["n"] += 1
        try:
            ev = evaluate_targets(with_values(p0, np.exp(x), parameters), "smooth", tgs, cases)
            r = np.array([ev.relative_errors[t.key] for t in tgs])
            if not np.all(np.isfinite(r)):
                raise EvaluationError("a target is not finite")
        except (PlirError, ValueError, np.linalg.LinAlgError):
            counter["fail"] += 1
            r = np.full(len(tgs), FAILURE_RESIDUAL)
        caches[key] = r
        return r

    return target_residual


def _least_squares(residual, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, ftol: float, xtol: float, max_evaluations: int):
    """scipy's bounded least squares (trust region reflective) with the fit's settings."""
    return least_squares(
        residual,
        x0,
        bounds=(lo, hi),
        method="trf",
        diff_step=DIFF_STEP,
        x_scale=1.0,
        ftol=ftol,
        xtol=xtol,
        gtol=1e-12,
        max_nfev=max_evaluations,
    )


def _jacobian_targets(targets: tuple, after_smooth: TargetEvaluation) -> tuple:
    """The identifiability Jacobian's targets: J for a J^P target whose penalty is inactive at the estimate."""
    return tuple(
        replace(t, quantity="charge_C")
        if t.quantity == "cost_C" and not t.is_location and after_smooth.cases[t.case].cost_C == after_smooth.cases[t.case].charge_C
        else t
        for t in targets
    )


def _target_jacobian(target_residual, x: np.ndarray, hi: np.ndarray, jac_targets: tuple) -> np.ndarray:
    """Forward-difference Jacobian of ``jac_targets``' residuals at ``x`` (backward where the step would pass ``hi``)."""
    r_est = target_residual(x, jac_targets)
    jac = np.empty((len(jac_targets), len(x)))
    for j in range(len(x)):
        h = DIFF_STEP * max(1.0, abs(x[j]))
        xj = x.copy()
        xj[j] = x[j] + h if x[j] + h <= hi[j] else x[j] - h  # stay inside the bounds
        jac[:, j] = (target_residual(xj, jac_targets) - r_est) / (xj[j] - x[j])
    return jac


def _bound_hits(parameters: tuple, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[set, set]:
    """The keys of the parameters within 0.01 (in log space: 1%) of their lower and of their upper bound."""
    near = 0.01  # within 1% of a bound
    lower_hit = {p.key for p, xi, l_ in zip(parameters, x, lo) if xi - l_ < near}
    upper_hit = {p.key for p, xi, h_ in zip(parameters, x, hi) if h_ - xi < near}
    return lower_hit, upper_hit


def calibrate(
    base: Params | None = None,
    parameters=PARAMETERS,
    targets=FIT_TARGETS,
    cases=FIT_CASES,
    target_values: dict | None = None,
    start: dict | None = None,
    prior_weight: float = PRIOR_WEIGHT,
    max_evaluations: int = 400,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    location_weight: float = LOCATION_WEIGHT,
    weights: dict | None = None,
) -> CalibrationResult:
    """Fit ``parameters`` so that the twin's ID model reproduces ``targets``.

    Residuals: the targets' relative errors (mode "smooth") and, with weight ``prior_weight``,
    each log-parameter's distance from its value in ``base`` (a weak ridge: it leaves the
    combinations the targets determine free, their singular values are well above the weight, and
    keeps the ones they do not at the base values instead of letting them drift; the same for every
    start, so fits from different starts minimise the same function). ``target_values``: {target key: value} replacing
    the dissertation's (synthetic tests). ``start``: {parameter key: value} (default: ``base``'s
    values, clipped into the bounds). ``max_evaluations``: least_squares' max_nfev. ``location_weight``: the
    location targets' hinge residuals are multiplied by it (the reported relative errors are not); ``weights``
    ({target key: weight}) overrides a target's weight (0: reported, not fitted; e.g. :data:`RECOMMENDED_WEIGHTS`).

    The identifiability analysis uses a forward-difference Jacobian at the estimate in which a
    J^P target whose penalty is inactive there is replaced by J: J^P has a kink on the limit
    boundary (the penalty's slope is 160 C per unit of 1/lambda), and the fit tends to end on it
    (Table 4.2's minimum lies on the boundary), where a difference across the kink would report the
    penalty's slope instead of the targets' sensitivity.
    """
    t_start = time.perf_counter()
    p0 = base if base is not None else Params()
    if target_values is not None:
        targets = _with_target_values(targets, target_values)
    parameters = tuple(parameters)
    lo, hi, v_base, x_prior, x0 = _log_space(p0, parameters, start)
    counter = {"n": 0, "fail": 0}
    target_residual = _target_residual_function(p0, parameters, targets, cases, counter)

    w = np.array([(weights or {}).get(t.key, location_weight if t.is_location else 1.0) for t in targets])

    def residual(x) -> np.ndarray:
        return np.concatenate([w * target_residual(x), prior_weight * (x - x_prior)])

    if np.all(target_residual(x0) == FAILURE_RESIDUAL):
        raise EvaluationError("the start cannot be evaluated (its waypoints are not reachable or its limits cannot be met)")
    sol = _least_squares(residual, x0, lo, hi, ftol, xtol, max_evaluations)
    x = sol.x
    est = np.exp(x)
    params = with_values(p0, est, parameters)
    after_smooth = evaluate_targets(params, "smooth", targets, cases)
    jac_targets = _jacobian_targets(targets, after_smooth)
    jac = _target_jacobian(target_residual, x, hi, jac_targets)
    lower_hit, upper_hit = _bound_hits(parameters, x, lo, hi)
    return CalibrationResult(
        parameters=parameters,
        targets=targets,
        start={p.key: float(v) for p, v in zip(parameters, np.exp(x0))},
        base_values={p.key: float(v) for p, v in zip(parameters, v_base)},
        estimate={p.key: float(v) for p, v in zip(parameters, est)},
        params=params,
        before=evaluate_targets(p0, "solve", targets, cases),
        after=evaluate_targets(params, "solve", targets, cases),
        before_smooth=evaluate_targets(p0, "smooth", targets, cases),
        after_smooth=after_smooth,
        identifiability=identifiability(jac, parameters, lower_hit, upper_hit, residual=list(after_smooth.relative_errors.values())),
        jacobian_targets=[f"{t.key}: {t.quantity}" for t in jac_targets],
        prior_weight=prior_weight,
        evaluations=counter["n"],
        failures=counter["fail"],
        wall_s=time.perf_counter() - t_start,
        status=int(sol.status),
        message=str(sol.message),
        jacobian=jac,
        location_weight=location_weight,
        weights={t.key: float(wi) for t, wi in zip(targets, w)},
    )


# --------------------------------------------------------------------------- derived values and checks


def derived_values(params: Params) -> dict:
    """Parameters that follow from calibrated ones by the twin's own rules: each actuator's
    ``integrator_limit`` is the stall current V_max / R (its documented source)."""
    return {f"{a}.integrator_limit": params[f"{a}.supply_voltage"] / params[f"{a}.resistance"] for a in ACTUATORS}


def with_derived(params: Params) -> Params:
    return params.replace(derived_values(params), source="calibrate (derived)")


#: Numbers the fit never sees, for hold-out checks: ID model (Sections 4.1, 4.2, 6.1.2) and closed loop
#: (the Simulink model: Table 4.2, Section 6.1.1).
HOLDOUT = {
    "tro1_optimum_r0_s": (0.065, "Sections 4.1.1.1, 4.1.3.1 (where the TRO minimum lies)"),
    "tro2_optimum_r0_s": (0.035, "Sections 4.1.1.2, 4.1.3.2"),
    "ito1_id_grid_min_r_s": ([1.3, 0.6], "Section 4.2.1.1, Table 4.2 (0.1 s grid)"),
    "ito1_id_grid_min_C": (2.10, "Section 4.2.1.1, Table 4.2"),
    "ito1_id_optimiser_r_s": ([1.2, 0.7], "Section 4.2.3.1, Table 4.2"),
    "ito1_id_optimiser_C": (2.14, "Section 4.2.3.1, Tables 4.1, 4.2"),
    "clamp_id_ito_r_s": ([0.6, 0.7, 0.4], "Section 6.1.2 (ID-model ITO of the clamp manoeuvre; its text gives 1.8 s, the intervals sum to 1.7 s)"),
    "ito1_full_at_r_C": (6.71, "Sections 4.2.1.2, 4.2.3.2, Table 4.2 (Simulink ITO of trajectory 1: global and optimiser minimum J^P "
                               "at r = [1.2, 0.7] s, no limit exceeded)"),
    "ito1_full_optimiser_r_s": ([1.2, 0.7], "Section 4.2.3.2, Table 4.2"),
    "full_over_id_ratio": (6.71 / 2.10, "Section 4.2.1.2 ('approximately three times'), Table 4.2: 6.71 C / 2.10 C"),
    "clamp_full_ito_r_s": ([0.7, 0.6, 0.5], "Section 6.1.1 (Simulink-model ITO of the clamp manoeuvre, 1.8 s)"),
}


def _ito_grid(scenario: Scenario, params: Params, step: float = 0.1, upper: float = 4.0) -> dict:
    """J^P of trajectory 1 on the ID model over the dissertation's grid (Section 4.2.1, 0.1 s to 4 s)."""
    q_wp = None
    axes = np.round(np.arange(step, upper + 1e-9, step), 10)
    best = (math.inf, None, None)
    for r0 in axes:
        for r1 in axes:
            try:
                if q_wp is None:
                    from plir_twin.sim.solver import waypoint_angles

                    q_wp = waypoint_angles(id_model(params, scenario.gripper).kin, scenario.waypoints)
                rec = solve(replace(scenario, interval_times=(float(r0), float(r1))), params, waypoint_q=q_wp)
            except PlirError:
                continue
            if rec.charge_penalised_C < best[0]:
                best = (rec.charge_penalised_C, [float(r0), float(r1)], rec.charge_C)
    return {"min_cost_C": best[0], "min_r_s": best[1], "min_charge_C": best[2], "step_s": step}


def id_checks(params: Params, grid: bool = True) -> dict:
    """The ID-model numbers the fit does not use, as experiments/chapter4.py computes them."""
    from plir_twin.optimise.intervals import optimise

    out: dict = {}
    for key, name in (("tro1", "tro_trajectory_1.toml"), ("tro2", "tro_trajectory_2.toml")):
        o = optimise(_scenario(name), "tro", "id", params)
        out[f"{key}_optimum"] = {
            "r0_s": o.x[0], "charge_C": o.record.charge_C, "duration_s": o.record.duration_s,
            "binding_limit": o.record.binding_limit, "evaluations": o.evaluations,
        }
    sc = _scenario("tro_trajectory_1.toml")
    o = optimise(sc, "ito", "id", params)
    out["ito1_optimiser"] = {"r_s": o.record.interval_times_s.tolist(), "cost_C": o.cost_C, "charge_C": o.record.charge_C, "evaluations": o.evaluations}
    rec = solve(replace(sc, interval_times=(1.3, 0.6)), params)
    out["ito1_at_1.3_0.6"] = {"cost_C": rec.charge_penalised_C, "charge_C": rec.charge_C, "limit_ratio": dict(rec.limit_ratio),
                              "binding_limit": rec.binding_limit}
    if grid:
        out["ito1_grid"] = _ito_grid(sc, params)
    o = optimise(_scenario("clamp.toml"), "ito", "id", params)
    out["clamp_ito"] = {"r_s": o.record.interval_times_s.tolist(), "duration_s": o.record.duration_s, "cost_C": o.cost_C,
                        "charge_C": o.record.charge_C, "evaluations": o.evaluations}
    return out


def closed_loop_checks(params: Params, optimise_too: bool = True, limits: str = "simulated") -> dict:
    """Closed-loop (full twin) numbers beside the Simulink model's, with ``params`` as given.

    Trajectory 1 at r = [1.2, 0.7] s rolled out once (J, J^P, limit ratios) and its ID-model J^P
    at the same r for the closed-loop / ID ratio; with ``optimise_too`` the closed-loop ITO of
    trajectory 1 and of the clamp manoeuvre (Nelder-Mead as in experiments/chapter4.py; the clamp without the
    clearance constraint, as the dissertation had none and its waypoints are inside the clamp's box at any times).
    ``limits``: the closed loop's limit check (:class:`~plir_twin.sim.closed_loop.Options`), "command" being the
    dissertation's flow (Sections 5.1.2.3-5.1.2.5).
    """
    from plir_twin.optimise.intervals import optimise
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.dynamics import tracking_charge

    out: dict = {}
    sc = replace(_scenario("tro_trajectory_1.toml"), interval_times=(1.2, 0.7))
    t0 = time.perf_counter()
    cmd = solve(sc, params)
    rec = simulate(cmd, params, Options(limits=limits))
    out["ito1_at_1.2_0.7"] = {
        "charge_C": rec.charge_C, "cost_C": rec.charge_penalised_C, "limit_ratio": dict(rec.limit_ratio),
        "violated": [k for k in LIMITS if rec.limit_ratio[k] > 1.0], "penalties_C": dict(rec.penalties_C),
        "id_cost_C": cmd.charge_penalised_C, "id_charge_C": cmd.charge_C,
        "full_over_id_cost": rec.charge_penalised_C / cmd.charge_penalised_C, "full_over_id_charge": rec.charge_C / cmd.charge_C,
        # the same command tracked perfectly by Appendix A's actuators (no controller): with their Coulomb friction
        # only, and with every term (plir_twin.sim.dynamics.tracking_charge; experiments/perfect_tracking.py)
        "tracking_coulomb_C": tracking_charge(cmd, params, ("load", "coulomb")), "tracking_C": tracking_charge(cmd, params),
        "wall_s": time.perf_counter() - t0,
    }
    if optimise_too:
        for key, name in (("ito1_optimiser", "tro_trajectory_1.toml"), ("clamp_ito", "clamp.toml")):
            o = optimise(_scenario(name), "ito", "full", params, Options(limits=limits), clearance=name != "clamp.toml")
            out[key] = {
                "r_s": o.record.interval_times_s.tolist(), "duration_s": o.record.duration_s, "cost_C": o.cost_C,
                "charge_C": o.record.charge_C, "limit_ratio": dict(o.record.limit_ratio),
                "violated": [k for k in LIMITS if o.record.limit_ratio[k] > 1.0], "evaluations": o.evaluations, "wall_s": o.wall_s,
            }
    return out


#: Issue 15 item 2's acceptance checks: (key, label, dissertation, tolerance, source). A location's tolerance is
#: per interval (s), a charge's relative. The closed-loop ones use Appendix A's friction and the Table A.3/A.4
#: gains, which the fit never touches.
ACCEPTANCE: tuple[tuple, ...] = (
    ("ito1_id_grid_min_r_s", "ID-model ITO of trajectory 1, 0.1 s grid minimum: r [s]", [1.3, 0.6], 0.1, "Section 4.2.1.1, Table 4.2"),
    ("ito1_id_grid_min_C", "ID-model ITO of trajectory 1, grid minimum: J^P [C]", 2.10, 0.10, "Section 4.2.1.1, Table 4.2"),
    ("tro1_optimum_r0_s", "TRO of trajectory 1, optimiser: r'_0 [s]", 0.065, 0.01, "Sections 4.1.1.1, 4.1.3.1"),
    ("tro1_optimum_C", "TRO of trajectory 1, optimiser: J [C]", 2.08, 0.10, "Section 4.1.3.1, Table 4.1"),
    ("tro2_optimum_r0_s", "TRO of trajectory 2, optimiser: r'_0 [s]", 0.035, 0.01, "Sections 4.1.1.2, 4.1.3.2"),
    ("tro2_optimum_C", "TRO of trajectory 2, optimiser: J [C]", 1.43, 0.10, "Section 4.1.3.2"),
    ("ito1_full_at_r_C", "closed loop, trajectory 1 at r = [1.2, 0.7] s: J [C]", 6.71, 0.15, "Sections 4.2.1.2, 4.2.3.2, Table 4.2"),
    ("ito1_full_optimiser_r_s", "closed-loop ITO of trajectory 1, optimiser: r [s]", [1.2, 0.7], 0.1, "Section 4.2.3.2, Table 4.2"),
    ("clamp_full_ito_r_s", "closed-loop ITO of the clamp manoeuvre: r [s]", [0.7, 0.6, 0.5], 0.1, "Section 6.1.1"),
)


def _acceptance_values(idc: dict, clc: dict) -> dict:
    """The twin's value of each ACCEPTANCE key from :func:`id_checks` and :func:`closed_loop_checks` outputs (None: not run)."""
    grid = idc.get("ito1_grid")
    return {
        "ito1_id_grid_min_r_s": grid["min_r_s"] if grid else None,
        "ito1_id_grid_min_C": grid["min_cost_C"] if grid else None,
        "tro1_optimum_r0_s": idc["tro1_optimum"]["r0_s"],
        "tro1_optimum_C": idc["tro1_optimum"]["charge_C"],
        "tro2_optimum_r0_s": idc["tro2_optimum"]["r0_s"],
        "tro2_optimum_C": idc["tro2_optimum"]["charge_C"],
        "ito1_full_at_r_C": clc["ito1_at_1.2_0.7"]["charge_C"],
        "ito1_full_optimiser_r_s": clc["ito1_optimiser"]["r_s"] if "ito1_optimiser" in clc else None,
        "clamp_full_ito_r_s": clc["clamp_ito"]["r_s"] if "clamp_ito" in clc else None,
    }


def acceptance(idc: dict, clc: dict) -> dict:
    """Each ACCEPTANCE check on one parameter set: {key: {label, dissertation, tolerance, source, twin, miss, met}}.

    ``miss``: the largest per-interval distance (s) for a location (signed for r'_0), the relative error for a charge; ``met``:
    miss within the tolerance (None where the check was not run, e.g. the grid or closed-loop ITO with --quick).
    """
    values = _acceptance_values(idc, clc)
    out = {}
    for key, label, diss, tol, source in ACCEPTANCE:
        v = values[key]
        if v is None:
            miss = None
        elif isinstance(diss, list):
            miss = max(abs(a - b) for a, b in zip(v, diss)) if len(v) == len(diss) else math.inf
        elif key.endswith("_s"):  # a location (s): the distance
            miss = v - diss
        else:  # a charge: the relative error
            miss = v / diss - 1.0
        met = None if miss is None else bool(abs(miss) <= tol + 1e-9)
        out[key] = {"label": label, "dissertation": diss, "tolerance": tol, "source": source, "twin": v,
                    "miss": miss if miss is None or math.isfinite(miss) else None, "met": met}
    return out


def calibrate_multistart(base: Params | None = None, parameters=PARAMETERS, starts=(None,), **kwargs) -> tuple[CalibrationResult, list[CalibrationResult]]:
    """:func:`calibrate` from each start ({parameter key: value}, None = the base values); returns the fit with
    the lowest weighted smooth residual (:attr:`CalibrationResult.fit_norm`; the first on a tie) and all of them."""
    fits = [calibrate(base, parameters, start=s, **kwargs) for s in starts]
    best = min(fits, key=lambda r: r.fit_norm)
    return best, fits
