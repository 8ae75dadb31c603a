"""Spacetime's SLSQP search (plir_twin.optimise.spacetime, search="slsqp"): its constraints, its result on the clamp
against a CMA-ES reference, its guardrails and its determinism."""

import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise import spacetime, spacetime_batch
from plir_twin.optimise.guard import Constraint
from plir_twin.plan.clearance import clearance
from plir_twin.scenario import from_waypoints, load
from plir_twin.sim.evaluator import IDModelEvaluator
from tests.conftest import ROOT

CLAMP = load(ROOT / "experiments/scenarios/clamp.toml")
#: guarded ITO's interval times on the ID-model clamp (intervals.optimise(CLAMP, "ito", "id"), 2026-12-25): its
#: waypoints hit the clamp (-13.1 mm), so the search starts infeasible
ITO_TIMES = [0.607836393484, 0.470659810408, 0.441473644343]
#: CMA-ES (the default search: population 10, two IPOP restarts, 120 generations, seed 0) from the same start, computed
#: once and written down (2026-12-25): 1426 evaluations, J = 3.5652 C, 10.1 mm from the clamp
CMA_REFERENCE_C = 3.5652247


def test_the_constraints_are_the_records_limits_and_the_clearance_parts():
    """Batch.constraints: the torque and battery-current rows are 1 - the record's limit ratios; the voltage rows are
    <= 1 exactly where the speed ratio is (eq. 2.21); the clearance parts' smallest is the path's distance."""
    ev = IDModelEvaluator()
    sp = spacetime.space(CLAMP)
    batch = spacetime.Batch(sp, ev, Constraint(CLAMP, ev), 1, windows=10)
    rng = np.random.default_rng(0)
    u0 = sp.encode(CLAMP.waypoints, [0.45, 0.4, 0.35])  # near the speed limit
    us = np.clip(u0 + rng.normal(0.0, 0.05, (24, sp.dim)), 0.0, 1.0)
    pts = [p for p in batch.evaluate(list(us)) if p is not None]
    n_j = len(batch.twin.joints)
    speed_ok = []
    for p in pts:
        f, g = batch.constraints(p)
        lr = p.record.limit_ratio
        assert f == p.record.charge_C and len(g) == 2 * n_j + 1 + 10 + 1
        assert 1.0 - g[:n_j].min() == pytest.approx(lr["torque"], rel=1e-12)
        assert 1.0 - g[2 * n_j] == pytest.approx(lr["current"], rel=1e-12)
        assert (g[n_j:2 * n_j].min() >= 0) == (lr["speed"] <= 1.0)
        speed_ok.append(lr["speed"] <= 1.0)
        d = p.clearance["commanded"].obstacles.distance_m
        parts = g[2 * n_j + 1:-1] * 0.01 + batch.constraint.required_m
        assert parts.min() == pytest.approx(min(d, batch.constraint.required_m + spacetime_batch.PART_CAP_M), abs=1e-12)
    assert 0 < sum(speed_ok) < len(speed_ok)  # both sides of the speed limit met


def test_slsqp_on_the_id_model_clamp_within_2_percent_of_cma_es_feasible_and_the_same_twice():
    a = spacetime.optimise(CLAMP, "id", start_times=ITO_TIMES, search="slsqp")
    b = spacetime.optimise(CLAMP, "id", start_times=ITO_TIMES, search="slsqp", seed=5)  # no random draw: the seed changes nothing
    assert not a.start.feasible and "collides" in a.start_note  # ITO's point strikes the clamp
    assert a.cost_C <= 1.02 * CMA_REFERENCE_C and a.cost_C == a.record.charge_C  # feasible: no penalty in J^P
    assert a.evaluations < 1426 / 4 and a.evaluations == len(a.trace) and a.population == sp_dim()
    assert a.best.feasible and max(a.record.limit_ratio.values()) <= 1.0
    measured = clearance(a.record, CLAMP)  # measured again, independently of the optimiser
    assert measured.obstacles.distance_m >= 0.01 and measured.line.distance_m > 0
    assert a.x == b.x and a.trace == b.trace and a.cost_C == b.cost_C and a.reason == b.reason
    assert [g.best_C for g in a.history] == [g.best_C for g in b.history]
    assert all(x >= y for x, y in zip([g.best_C for g in a.history], [g.best_C for g in a.history][1:]))
    assert a.success and a.reason == "" and "J moved by less than 0.01 C in 2 iterations" in a.message
    # the last interval ends near ITO's 0.3 s bound (Section 4.2.3), off it: a result on it with J still falling
    # towards it would not be successful (_settle's probe)
    assert 0.3 < a.record.interval_times_s[-1] < 0.31


def sp_dim() -> int:
    return spacetime.space(CLAMP).dim


def test_slsqp_stops_where_a_further_step_saves_little_and_never_above_its_start():
    sc = from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)])
    short = spacetime.optimise(sc, "id", start_times=[0.666386121272, 0.427112470766], search="slsqp")
    longer = spacetime.optimise(sc, "id", start_times=[0.666386121272, 0.427112470766], search="slsqp", stall_generations=4)
    for r in (short, longer):
        assert r.success and r.cost_C < r.start.cost_C and r.start.feasible and "J moved by less than 0.01 C" in r.message
        moved = [g.generation_best_C for g in r.history[-5:]]
        assert r.history[-1].feasible
    assert longer.generations > short.generations and longer.cost_C < short.cost_C - 0.02
    assert f"in {spacetime.SLSQP_STALL} iterations" in short.message and "in 4 iterations" in longer.message
    assert max(moved) - min(moved) < spacetime.SLSQP_SAVE_C
    capped = spacetime.optimise(sc, "id", start_times=[0.666386121272, 0.427112470766], search="slsqp", max_generations=2)
    assert not capped.success and "did not converge" in capped.reason and capped.generations <= 2


def test_slsqp_needs_the_id_model():
    with pytest.raises(ScenarioError, match="search 'slsqp' needs the ID model"):
        spacetime.optimise(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]), "full", search="slsqp")
    with pytest.raises(ScenarioError, match="search must be one of cma, de, slsqp"):
        spacetime.optimise(CLAMP, "id", search="bfgs")


def test_a_gradient_batch_solves_ik_once_per_waypoint_target_and_builds_the_same_commands(monkeypatch):
    """Batch._ik caches each intermediate waypoint's IK by its exact target: a finite-difference batch (one coordinate
    of one waypoint, or one time, moved per point) asks the solver only for the targets it has not met, and each
    command is the one built with every waypoint solved afresh."""
    ev = IDModelEvaluator()
    sp = spacetime.space(CLAMP)
    batch = spacetime.Batch(sp, ev, Constraint(CLAMP, ev), 1, windows=10)
    u0 = sp.encode(CLAMP.waypoints, ITO_TIMES)
    us = [u0] + [u0 + 0.01 * np.eye(sp.dim)[i] for i in range(sp.dim)]
    targets = {(i, *map(float, sp.decode(batch.key(u))[0][i])) for u in us for i in range(1, sp.n_wp + 1)}
    calls = []
    solve = batch.kin.ik
    monkeypatch.setattr(batch.kin, "ik", lambda target, start=None: calls.append(tuple(target)) or solve(target, start=start))
    cached = [batch._build(batch.key(u)) for u in us]
    n_wp = sp.n_wp
    assert len(calls) == len(targets) and len(set(calls)) == len(calls)  # each distinct target solved once
    assert n_wp < len(calls) <= n_wp + 3 * n_wp < n_wp * len(us) / 2  # the base's, then at most one per moved coordinate
    fresh = spacetime.Batch(sp, ev, Constraint(CLAMP, ev), 1, windows=10)
    monkeypatch.setattr(fresh, "_ik", lambda i, target: solve(target, start=fresh.q_start[i]).q)  # no cache
    for u, c in zip(us, cached):
        f = fresh._build(fresh.key(u))
        assert np.array_equal(f.waypoint_q, c.waypoint_q) and np.array_equal(f.waypoint_times_s, c.waypoint_times_s)
        t = np.linspace(0.0, c.waypoint_times_s[-1], 50)
        assert np.array_equal(f.trajectory(t), c.trajectory(t))
