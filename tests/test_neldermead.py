"""The Nelder-Mead port (plir_twin/optimise/neldermead.py): scipy's iterates bit for bit, and thresholds that change nothing."""

import numpy as np
import pytest
from scipy.optimize import minimize as scipy_minimize
from scipy.optimize import rosen

from plir_twin.optimise import intervals, neldermead
from plir_twin.scenario import load as load_scenario

CASES = [  # (function, x0, options): no bounds, bounds with the ITO's initial simplex and budget, ties, maxiter
    (rosen, [1.3, 0.7, 0.8], {}),
    (rosen, [1.3, 0.7], {"bounds": [(0.3, 2.0)] * 2, "initial_simplex": [[1.3, 0.7], [2.0, 0.7], [1.3, 2.0]], "xatol": 1e-3, "fatol": 1e-3,
                         "maxfev": 50}),
    (lambda x: float(np.sum((x - 0.35) ** 2) + 0.1 * np.sum(np.abs(x))), [0.4, 0.4, 0.4], {"bounds": [(0.3, 2.0)] * 3, "xatol": 1e-3,
                                                                                         "fatol": 1e-3, "maxfev": 400}),
    (lambda x: float(np.floor(10 * x[0]) + np.floor(10 * x[1])), [0.4, 0.4], {"bounds": [(0.3, 2.0)] * 2}),  # plateaus: equal values
    (rosen, [0.0, 0.0], {"maxiter": 30}),
    (lambda x: float(np.sum(x ** 2)), [1.99, 1.99], {"bounds": [(0.3, 2.0)] * 2}),  # initial vertices above the bound, reflected into it
]


def _scipy(f, x0, opts):
    opts = dict(opts)
    bounds = opts.pop("bounds", None)
    return scipy_minimize(f, x0, method="Nelder-Mead", bounds=bounds, options=opts)


def _logged(f, log):
    def g(x):
        log.append(np.array(x))
        return f(x)
    return g


@pytest.mark.parametrize("f, x0, opts", CASES)
def test_the_port_gives_scipys_calls_iterates_and_result_bit_for_bit(f, x0, opts):
    a_log, b_log = [], []
    a = _scipy(_logged(f, a_log), x0, opts)
    b = neldermead.minimize(_logged(f, b_log), x0, **opts)
    assert len(a_log) == len(b_log) > 20
    assert all(np.array_equal(p, q) for p, q in zip(a_log, b_log))  # every point asked for, in order
    assert np.array_equal(a.x, b.x) and a.fun == b.fun and (a.nit, a.nfev, a.status, a.message) == (b.nit, b.nfev, b.status, b.message)
    assert np.array_equal(a.final_simplex[0], b.final_simplex[0]) and np.array_equal(a.final_simplex[1], b.final_simplex[1])


@pytest.mark.parametrize("f, x0, opts", CASES)
def test_a_lower_bound_at_the_threshold_changes_no_decision(f, x0, opts):
    """``bounded`` answers every trial point that its threshold rejects with the threshold itself (or just above it,
    strict): the least lower bound allowed, so the most a rejected value can move. Same points, same result."""
    a_log, b_log, bounds_used = [], [], []

    def bounded(x, limit, strict):
        b_log.append(np.array(x))
        v = f(x)
        if (v > limit) if strict else (v >= limit):
            bounds_used.append(v)
            return np.nextafter(limit, np.inf) if strict else limit
        return v

    a = _scipy(_logged(f, a_log), x0, opts)
    b = neldermead.minimize(_logged(f, b_log), x0, bounded=bounded, **opts)
    assert bounds_used  # the thresholds did reject points
    assert len(a_log) == len(b_log) and all(np.array_equal(p, q) for p, q in zip(a_log, b_log))
    assert np.array_equal(a.x, b.x) and a.fun == b.fun and (a.nit, a.nfev, a.message) == (b.nit, b.nfev, b.message)


def test_only_trial_points_get_a_threshold_and_it_is_the_value_they_must_beat():
    """Rosenbrock from scipy's simplex: the initial vertices and shrink points are asked without a threshold; each
    threshold is the worst vertex (reflection, inside contraction) or the reflection's value (expansion, outside
    contraction, strict), so a trial point below it is kept as a vertex."""
    seen = []

    def bounded(x, limit, strict):
        v = rosen(x)
        seen.append((v, limit, strict))
        return v

    res = neldermead.minimize(rosen, [1.3, 0.7, 0.8], bounded=bounded, maxfev=200)
    assert res.success and 100 < len(seen) <= res.nfev - 4  # the 4 initial vertices are never asked with a threshold
    assert any(s for _, _, s in seen) and any(not s for _, _, s in seen)
    assert all(np.isfinite(limit) for _, limit, _ in seen)


def _scipy_like(fun, x0, *, bounds, initial_simplex, xatol, fatol, maxfev, bounded=None):
    return scipy_minimize(fun, x0, method="Nelder-Mead", bounds=bounds,
                          options={"initial_simplex": initial_simplex, "xatol": xatol, "fatol": fatol, "maxfev": maxfev})


@pytest.mark.parametrize("scenario, method", [("experiments/scenarios/ito_trajectory_1.toml", "ito"),
                                              ("experiments/scenarios/clamp.toml", "ito"),
                                              ("experiments/scenarios/tro_trajectory_2.toml", "tro")])
def test_ito_and_tro_give_scipys_iterates_on_the_id_model(monkeypatch, scenario, method):
    """The ITO and TRO cases of Chapter 4 on the ID model: every evaluation of the trace, the optimum and the message
    as scipy's minimize gave them before the port."""
    sc = load_scenario(scenario)
    port = intervals.optimise(sc, method, "id")
    monkeypatch.setattr(intervals.neldermead, "minimize", _scipy_like)
    ref = intervals.optimise(sc, method, "id")
    assert port.evaluations == ref.evaluations >= 10
    assert [e.__dict__ for e in port.trace] == [e.__dict__ for e in ref.trace]
    assert (port.x, port.cost_C, port.iterations, port.message, port.success, port.reason) == (ref.x, ref.cost_C, ref.iterations, ref.message,
                                                                                               ref.success, ref.reason)
