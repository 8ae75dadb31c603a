"""A generation's clearances at once (plir_twin.plan.clearance.ClearanceChecker.paths, fast_poses) and the spacetime
search that uses them (Constraint.measure_many): the same numbers as one path at a time."""

import numpy as np
import pytest

from plir_twin.model.twin import as_twin
from plir_twin.optimise import spacetime
from plir_twin.optimise.guard import Constraint
from plir_twin.plan.clearance import Clearance, checker_for, record_qpos
from plir_twin.scenario import from_waypoints, load
from plir_twin.sim.evaluator import IDModelEvaluator
from tests.conftest import ROOT

CLAMP = load(ROOT / "experiments/scenarios/clamp.toml")


def _records(scenario, n: int, spreads=(0.01, 0.1, 0.4), seed: int = 0):
    """ID-model records of random points round the scenario's waypoints at clamp-like interval times."""
    ev = IDModelEvaluator()
    sp = spacetime.space(scenario)
    batch = spacetime.Batch(sp, ev, Constraint(scenario, ev), 1)
    rng = np.random.default_rng(seed)
    u0 = sp.encode(scenario.waypoints, [0.6] * sp.n)
    cmds = []
    for spread in spreads:
        us = np.clip(u0 + rng.normal(0.0, spread, (n, sp.dim)), 0.0, 1.0)
        cmds += [c for c in (batch._build(batch.key(u)) for u in us) if c is not None]
    return ev, batch, ev.evaluate_batch(cmds)


def test_fast_poses_are_mj_kinematics_frames_to_round_off():
    twin = as_twin(None, "front")
    checker = checker_for(CLAMP, twin)
    _, _, recs = _records(CLAMP, 3, spreads=(0.3,))
    q = np.concatenate([record_qpos(checker.model, r) for r in recs])
    q[:, checker.model.joint("core_backlash").qposadr[0]] = 0.01  # a backlash hinge turned: it is composed too
    pos, mat = checker.poses(q)
    fpos, fmat = checker.fast_poses(q)
    assert pos.shape == fpos.shape == (len(q), 12, 3) and mat.shape == fmat.shape
    assert np.abs(fpos - pos).max() < 1e-12 and np.abs(fmat - mat).max() < 1e-12
    assert np.abs(pos[1:] - pos[:-1]).max() > 0.01  # the frames differ: not one pose compared with itself


def test_a_generation_measured_at_once_is_each_path_measured_alone():
    """paths() against path() (mj_geomDistance over every pair the sphere and separating-axis bounds leave): equal,
    distance, time, part and obstacle, on colliding, close and clear candidates."""
    _, batch, recs = _records(CLAMP, 14)
    checker = batch.constraint.checker
    alone = [checker.path(r) for r in recs]
    together = checker.paths(recs)
    assert together == alone and len(recs) >= 36
    d = np.array([c.obstacles.distance_m for c in alone])
    assert (d < 0).any() and ((d > 0) & (d < 0.01)).any() and (d >= 0.01).any()  # all three kinds met
    assert checker.paths([]) == []
    line_only = from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)])
    _, b2, recs2 = _records(line_only, 4, spreads=(0.05,))
    got = b2.constraint.checker.paths(recs2)
    assert got == [b2.constraint.checker.path(r) for r in recs2]
    assert all(c.obstacles == Clearance(None) and c.line.distance_m > 0 for c in got)


def test_measure_many_is_measure_of_each_record():
    ev, batch, recs = _records(CLAMP, 4, spreads=(0.05,))
    constraint = batch.constraint
    assert constraint.measure_many(recs) == [constraint.measure(r) for r in recs]


def test_the_search_with_a_generation_measured_at_once_is_the_search_one_path_at_a_time(monkeypatch):
    kw = {"seed": 2, "population": 6, "max_generations": 5, "restarts": 0, "workers": 1, "start_times": [0.6, 0.47, 0.44]}
    fast = spacetime.optimise(CLAMP, "id", **kw)
    monkeypatch.setattr(Constraint, "measure_many", lambda self, records: [self.measure(r) for r in records])
    slow = spacetime.optimise(CLAMP, "id", **kw)
    assert fast.trace == slow.trace and fast.x == slow.x and fast.cost_C == slow.cost_C
    assert fast.best.clearance_json() == slow.best.clearance_json()
    assert any(t["breaks"] for t in fast.trace) and len({t["cost_C"] for t in fast.trace}) > 10  # colliding points, all costed apart
    assert fast.evaluations == pytest.approx(len(fast.trace))


def _brute_box_minima(checker, record, windows: int) -> np.ndarray:
    """Each part's smallest box distance, every pair at every frame (distances_at: mj_kinematics, mj_geomDistance)."""
    q = record_qpos(checker.model, record)
    per_frame = np.array([min(d for (part, ob), d in checker.distances_at(qk).items() if ob != "line") for qk in q])
    part = np.minimum(np.arange(len(q)) * windows // len(q), windows - 1)
    return np.array([per_frame[part == w].min() for w in range(windows)])


def test_a_paths_parts_are_each_parts_own_minimum_and_the_smallest_is_the_paths(monkeypatch):
    """paths_windows (spacetime's SLSQP constraints): each of 10 parts' minimum equals every pair at every frame of it
    measured alone; the path's own clearance is path()'s; with a cap, a part left unmeasured reads inf and is truly
    at least that far, the measured ones are unchanged."""
    _, batch, recs = _records(CLAMP, 2, spreads=(0.01, 0.3))
    checker = batch.constraint.checker
    got, W = checker.paths_windows(recs, 10)
    assert got == [checker.path(r) for r in recs] and W.shape == (len(recs), 10)
    brute = np.array([_brute_box_minima(checker, r, 10) for r in recs])
    assert np.allclose(W, brute, rtol=0, atol=1e-12)
    assert np.allclose(W.min(axis=1), [c.obstacles.distance_m for c in got], rtol=0, atol=0)
    assert np.ptp(W, axis=1).min() > 0.02  # the parts differ: some near the clamp, some far from it
    cap = 0.02  # what spacetime asks: the clearance, 1 cm, + PART_CAP_M
    got_cap, Wc = checker.paths_windows(recs, 10, cap)
    assert got_cap == got
    skipped = np.isinf(Wc)
    assert skipped.any() and np.all(brute[skipped] >= cap) and np.array_equal(Wc[~skipped], W[~skipped])
    line_only = from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)])
    _, b2, recs2 = _records(line_only, 2, spreads=(0.05,))
    paths2, W2 = b2.constraint.checker.paths_windows(recs2, 4)
    assert np.all(np.isinf(W2)) and paths2 == b2.constraint.checker.paths(recs2)
    calls = []
    here = type(checker)._minima
    monkeypatch.setattr(type(checker), "_minima", lambda self, *a: calls.append(len(a[0])) or here(self, *a))
    checker.paths(recs)
    assert calls == [2 * len(recs)]  # paths(): one pass, a box and a line search per record, nothing measured twice
