"""Calibration of the twin's unknowns (lengths, masses, V_max, I_peak) against the dissertation's ID-model numbers.

A residual definition over :mod:`plir_twin.identify.core`: the targets' relative errors (:mod:`plir_twin.identify.targets`,
mode "smooth") over the logarithms of the :class:`~plir_twin.identify.core.Parameter` s, with a weak prior, minimised by
:func:`plir_twin.identify.solvers.minimise` (least squares); identifiability from the SVD of the targets' Jacobian
(:func:`~plir_twin.identify.core.forward_difference`). Hold-out checks: :mod:`plir_twin.identify.checks`.
docs/identification.md, "Calibration", has the method and what was measured.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from plir_twin.exceptions import EvaluationError, PlirError
from plir_twin.identify.checks import ACCEPTANCE, HOLDOUT, acceptance, closed_loop_checks, id_checks  # noqa: F401
from plir_twin.identify.core import Parameter, Sequential, apply, forward_difference
from plir_twin.identify.solvers import LeastSquares, minimise
from plir_twin.identify.targets import (  # noqa: F401  (public names of this module before the split)
    ALONG_BOUNDARY_KEYS,
    CASES,
    FIT_CASES,
    FIT_TARGETS,
    ITO_ALONG_BOUNDARY_STEPS,
    ITO_GRID_STEP_S,
    LOCATION_CASES,
    LOCATION_TARGETS,
    RECOMMENDED_LOCATION_WEIGHT,
    RECOMMENDED_WEIGHTS,
    SCENARIOS,
    SMOOTH_IK_ITERATIONS,
    SMOOTH_IK_TOLERANCE_M,
    TARGETS,
    TRO_BRACKET_S,
    Case,
    CaseResult,
    Target,
    TargetEvaluation,
    evaluate_case,
    evaluate_targets,
)
from plir_twin.params import ACTUATORS, Params, overlay_text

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


# --------------------------------------------------------------------------- parameters


#: Supply voltage: one V_max for all four actuators (Section 2.3.4.2 speaks of "the" supply).
VOLTAGE_NAMES = tuple(f"{a}.supply_voltage" for a in ACTUATORS)
MASS_NAMES = ("mass.gripper", "mass.arm", "mass.core")
#: Plausibility bounds (m, kg, V, A) of the individual parameters.
LENGTH_BOUNDS = (0.2, 0.6)
MASS_BOUNDS = (0.2, 5.0)

#: Every unknown the issue names, one value each (V_max shared): the identifiability analysis.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter.of("geometry.arm_length", *LENGTH_BOUNDS),
    Parameter.of("geometry.core_length", *LENGTH_BOUNDS),
    Parameter.of("geometry.core_drop", 0.005, 0.15),
    Parameter.of("geometry.gripper_com_drop", 0.005, 0.1),
    Parameter.of("mass.gripper", *MASS_BOUNDS),
    Parameter.of("mass.arm", *MASS_BOUNDS),
    Parameter.of("mass.core", *MASS_BOUNDS),
    Parameter("supply_voltage", VOLTAGE_NAMES, 6.0, 24.0, "V", "V_max, shared by the four actuators"),
    Parameter.of("battery.peak_current", 2.0, 30.0),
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
    return np.array([p.value_in(params, b) for p in parameters])


def with_values(base: Params, values, parameters=PARAMETERS, source: str = "calibrate") -> Params:
    """``base`` with each fitted quantity set (all of a quantity's names get its value, or base x factor)."""
    return apply(base, parameters, values, source)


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
    """The core's least squares backend with the fit's settings: scipy's trf with its own 2-point Jacobian (step DIFF_STEP)."""
    backend = LeastSquares(diff_step=DIFF_STEP, x_scale=1.0, ftol=ftol, xtol=xtol, gtol=1e-12, max_nfev=max_evaluations)
    return minimise(Sequential(residual), x0, lo, hi, backend)


def _jacobian_targets(targets: tuple, after_smooth: TargetEvaluation) -> tuple:
    """The identifiability Jacobian's targets: J for a J^P target whose penalty is inactive at the estimate."""
    return tuple(
        replace(t, quantity="charge_C")
        if t.quantity == "cost_C" and not t.is_location and after_smooth.cases[t.case].cost_C == after_smooth.cases[t.case].charge_C
        else t
        for t in targets
    )


def _target_jacobian(target_residual, x: np.ndarray, hi: np.ndarray, jac_targets: tuple) -> np.ndarray:
    """Forward-difference Jacobian of ``jac_targets``' residuals at ``x`` (backward where the step would pass ``hi``):
    steps DIFF_STEP x max(1, |x|), divided by the step taken."""
    steps = DIFF_STEP * np.maximum(1.0, np.abs(x))
    return forward_difference(Sequential(lambda y: target_residual(y, jac_targets)), x, steps, hi, taken_step=True)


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
    """Fit ``parameters`` so that the twin's ID model reproduces ``targets`` (docs/identification.md, "Calibration").

    Residuals: the targets' relative errors (mode "smooth"; a location target's hinge times ``location_weight``, a
    target's weight from ``weights``, 0: reported, not fitted) and each log-parameter's distance from its ``base``
    value times ``prior_weight`` (a weak ridge). ``target_values``: {target key: value} replacing the dissertation's.
    ``start``: {parameter key: value} (default: ``base``'s, clipped into the bounds). ``max_evaluations``: scipy's
    max_nfev. The identifiability Jacobian replaces a J^P target whose penalty is inactive at the estimate by J.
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
    return _result(p0, parameters, targets, cases, target_residual, sol, (lo, hi, x0, v_base), counter, prior_weight, location_weight, w, t_start)


def _result(p0: Params, parameters, targets, cases, target_residual, sol, space, counter: dict, prior_weight: float,
            location_weight: float, w: np.ndarray, t_start: float) -> CalibrationResult:
    """The calibration's result at ``sol.x``: the targets before and after in both modes, the identifiability Jacobian."""
    lo, hi, x0, v_base = space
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


def calibrate_multistart(base: Params | None = None, parameters=PARAMETERS, starts=(None,), **kwargs) -> tuple[CalibrationResult, list[CalibrationResult]]:
    """:func:`calibrate` from each start ({parameter key: value}, None = the base values); returns the fit with
    the lowest weighted smooth residual (:attr:`CalibrationResult.fit_norm`; the first on a tie) and all of them."""
    fits = [calibrate(base, parameters, start=s, **kwargs) for s in starts]
    best = min(fits, key=lambda r: r.fit_norm)
    return best, fits
