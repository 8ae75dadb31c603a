"""RobustEvaluator's early-stopping evaluation (optimise/robust.py) and the robust ITO on it: the same result with fewer rollouts."""

import pytest
from scipy.optimize import minimize as scipy_minimize

from plir_twin.optimise import distribution as D
from plir_twin.optimise import intervals
from plir_twin.optimise import robust as R
from plir_twin.optimise.intervals import Objective
from plir_twin.params import Params
from plir_twin.scenario import Box
from plir_twin.scenario import load as load_scenario
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.solver import solve

SHORT = "experiments/scenarios/ito_trajectory_1.toml"  # 1.9 s, no obstacles
DIST = D.Distribution(marginals=(D.Marginal("core.static_friction", "uniform", 0.001, 0.1),
                                 D.Marginal("front_arm.static_friction", "uniform", 0.01, 0.08)), source="inline")


@pytest.fixture
def p(tmp_path):
    """Parameters with 0.1 s holds: short rollouts."""
    f = tmp_path / "holds.toml"
    f.write_text("[protocol]\npre_hold = 0.1\npost_hold = 0.1\n")
    return Params().with_overlay(f)


class _Counting:
    """simulate_batch, counting the rollouts asked of it."""

    def __init__(self, fn):
        self.fn, self.rollouts = fn, 0

    def __call__(self, commands, *a, **k):
        self.rollouts += len(commands)
        return self.fn(commands, *a, **k)


def _same_record(a, b):
    assert a.charge_penalised_C == b.charge_penalised_C and a.charge_C == b.charge_C
    assert a.penalties_C == b.penalties_C and a.extra["robust"] == b.extra["robust"]


def test_a_bounded_evaluation_gone_to_the_end_is_evaluates_to_the_bit(p, monkeypatch):
    """Chunks of 2, 2 and the remaining 2 samples (the nominal twin with the first): without a stop, or resumed after one, the record is
    evaluate()'s (every figure of extra["robust"] too); stopped after the first chunk its cost is a lower bound, the
    largest J^P of the first two samples, computed again here with simulate()."""
    monkeypatch.setattr(R, "BOUND_CHUNKS", (2, 2))
    c = solve(load_scenario(SHORT), p).command
    box = Box("wall", (-0.2, 0.05, 0.35), (0.2, 0.2, 0.45))
    ev = R.RobustEvaluator(DIST, 6, seed=2, params=p, boxes=[box], clearance_m=0.01, quantile=1.0)
    full = ev.evaluate(c)
    rec, part = R.RobustEvaluator(DIST, 6, seed=2, params=p, boxes=[box], clearance_m=0.01, quantile=1.0).evaluate_bounded(c, None)
    _same_record(rec, full)
    assert part.complete(6) and "evaluated_samples" not in rec.extra["robust"]
    ev2 = R.RobustEvaluator(DIST, 6, seed=2, params=p, boxes=[box], clearance_m=0.01, quantile=1.0)
    asked = []
    low, part = ev2.evaluate_bounded(c, lambda r: asked.append(r.charge_penalised_C) or True)
    assert len(asked) == 1 and low.extra["robust"]["evaluated_samples"] == 2 and not part.complete(6)
    jp = [simulate(c, DIST.sample(p, 2, i), Options(seed=D.noise_seed(2, i))).charge_penalised_C for i in range(2)]
    first = low.extra["robust"]
    assert first["charge_penalised_C"] == max(jp)  # samples 0 and 1 first: no complete evaluation has ordered them yet
    assert low.charge_penalised_C <= full.charge_penalised_C
    assert first["violating_samples"] <= full.extra["robust"]["violating_samples"]
    done, part = ev2.evaluate_bounded(c, lambda r: False, part)  # gone on with: the rest of the samples
    _same_record(done, full)
    assert part.complete(6)
    share = [o.charge_penalised_C for o in (part.outcomes[i] for i in range(6))]
    assert ev2._order == sorted(range(6), key=lambda i: (-share[i], i))  # the costliest first next time


def test_only_the_largest_j_p_bounds_the_cost(p):
    """With the mean (or a quantile below 1) a part of the samples bounds nothing: the stop is never asked."""
    c = solve(load_scenario(SHORT), p).command
    for q in (None, 0.9):
        ev = R.RobustEvaluator(DIST, 5, seed=1, params=p, quantile=q)
        assert not ev.bounds_cost
        rec, part = ev.evaluate_bounded(c, lambda r: pytest.fail("asked"))
        assert part.complete(5)
        _same_record(rec, R.RobustEvaluator(DIST, 5, seed=1, params=p, quantile=q).evaluate(c))


def _scipy_like(fun, x0, *, bounds, initial_simplex, xatol, fatol, maxfev, bounded=None):
    return scipy_minimize(fun, x0, method="Nelder-Mead", bounds=bounds,
                          options={"initial_simplex": initial_simplex, "xatol": xatol, "fatol": fatol, "maxfev": maxfev})


def test_the_robust_ito_stops_rejected_points_early_and_gives_scipys_result(p, monkeypatch):
    """ITO on the largest J^P over 5 twins, in chunks of 1, 1, 1 and 2 samples: the same evaluations (points, order), the same cost at
    every point evaluated to the end, the same optimum, record and verdict as scipy's Nelder-Mead evaluating every
    twin of every point, with fewer rollouts; a point stopped early has a lower bound of its cost in the trace."""
    monkeypatch.setattr(R, "BOUND_CHUNKS", (1, 1, 1))
    sc = load_scenario(SHORT)
    runs = {}
    for name in ("scipy", "port"):
        counting = _Counting(R.simulate_batch)
        monkeypatch.setattr(R, "simulate_batch", counting)
        if name == "scipy":
            monkeypatch.setattr(intervals.neldermead, "minimize", _scipy_like)
        res = intervals.optimise(sc, "ito", R.RobustEvaluator(DIST, 5, seed=1, params=p, quantile=1.0), max_evaluations=30)
        runs[name] = (res, counting.rollouts)
        monkeypatch.undo()
        monkeypatch.setattr(R, "BOUND_CHUNKS", (1, 1, 1))
    (ref, n_ref), (port, n_port) = runs["scipy"], runs["port"]
    assert all(e.complete for e in ref.trace) and ref.evaluations == port.evaluations >= 20
    stopped = [i for i, e in enumerate(port.trace) if not e.complete]
    assert len(stopped) >= 3 and n_port <= n_ref - 2 * len(stopped)  # on the whole each stopped point saved at least 2 of its 6 rollouts
    assert [e.x for e in port.trace] == [e.x for e in ref.trace]
    for a, b in zip(ref.trace, port.trace):
        assert b.cost_C == a.cost_C if b.complete else b.cost_C <= a.cost_C
    assert (port.x, port.cost_C, port.iterations, port.message, port.success, port.reason) == (ref.x, ref.cost_C, ref.iterations, ref.message,
                                                                                               ref.success, ref.reason)
    _same_record(port.record, ref.record)


def test_a_stopped_point_that_could_be_the_best_is_completed(p):
    """A point stopped early before any complete one: points() goes on with it (its trace entry too), so the best
    point is chosen on complete costs; its cost is then a fresh complete evaluation's."""
    sc = load_scenario(SHORT)
    obj = Objective(sc, "ito", R.RobustEvaluator(DIST, 9, seed=1, params=p, quantile=1.0))
    x = [1.0, 0.9]
    low = obj.point(x, limit=-1.0).cost_C  # any bound rejects it
    assert not obj.trace[0].complete and len(obj.trace) == 1
    pts = obj.points()
    assert len(pts) == 1 and obj.trace[0].complete and len(obj.trace) == 1
    fresh = Objective(sc, "ito", R.RobustEvaluator(DIST, 9, seed=1, params=p, quantile=1.0)).point(x)
    assert pts[0].cost_C == obj.trace[0].cost_C == fresh.cost_C >= low
    assert obj.point(x, limit=-1.0) is pts[0]  # complete now: not evaluated again
