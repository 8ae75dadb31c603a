"""A generation's clearances at once (plir_twin.plan.clearance.ClearanceChecker.paths, fast_poses) and the spacetime
search that uses them (Constraint.measure_many): the same numbers as one path at a time."""

import numpy as np
import pytest

from plir_twin.model.twin import as_twin
from plir_twin.optimise import spacetime
from plir_twin.optimise.guard import Constraint
from plir_twin.plan.clearance import Clearance, checker_for, record_qpos, segment_box_distance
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


def test_the_exact_capsule_to_box_distance_is_mj_geomDistance_to_1e_9_m():
    """segment_box_distance less the radius (tight_bounds' capsule-against-box bound): mj_geomDistance's distance of
    the robot's arm capsules from the clamp box to 1e-9 m at random poses round it, apart and touching; the
    segment's own distance 0 where it passes through the box. Hand values: a vertical segment 0.3 m beside a unit
    box's face, and one past its edge (3, 4 off: 5)."""
    import mujoco

    checker = checker_for(CLAMP, as_twin(None, "front"))
    m, (_, lo, hi) = checker.model, checker.boxes[0]
    caps = [i for i, g in enumerate(checker.geoms) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert [checker.names[i] for i in caps] == ["rear_arm", "front_arm"]
    checker.data.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, checker.data)
    rng = np.random.default_rng(3)
    got, ref = [], []
    for _ in range(600):
        i = caps[rng.integers(2)]
        pos = rng.uniform(lo - 0.2, hi + 0.2)
        quat = rng.normal(size=4)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, quat / np.linalg.norm(quat))
        radius, half_length = m.geom_size[checker.geoms[i]][:2]
        axis = mat.reshape(3, 3)[:, 2]
        got.append(segment_box_distance((pos - half_length * axis)[None], (pos + half_length * axis)[None], ((lo + hi) / 2)[None],
                                        ((hi - lo) / 2)[None])[0] - radius)
        ref.append(checker._distance(pos, mat.reshape(3, 3), i, 1, 10.0))
    got, ref = np.array(got), np.array(ref)
    apart = ref > 0
    assert 200 < apart.sum() < 600 and ref[apart].min() < 0.005  # apart, some within 5 mm, and some touching
    assert np.abs(got[apart] - ref[apart]).max() < 1e-9
    assert np.all(got[~apart] <= 1e-9)  # touching: the segment comes within the radius
    c, h = np.zeros((3, 3)), np.ones((3, 3))
    a = np.array([[1.3, 0.0, -2.0], [4.0, 5.0, -2.0], [0.0, 0.0, -2.0]])
    b = np.array([[1.3, 0.0, 2.0], [4.0, 5.0, 2.0], [0.0, 0.0, 2.0]])
    assert segment_box_distance(a, b, c, h) == pytest.approx([0.3, 5.0, 0.0], abs=1e-15)


def test_the_capsules_tight_bound_is_their_distance_less_its_margin(monkeypatch):
    """tight_bounds of the arms against the clamp at fast_poses' frames: never above mj_geomDistance at poses()'
    frames, and within BOUND_MARGIN_M + 1e-9 m of it where apart (the separating-axis gaps alone are looser); the
    paths measured with it are those measured one at a time, with fewer distance queries."""
    from plir_twin.plan import clearance as cl

    checker = checker_for(CLAMP, as_twin(None, "front"))
    _, _, recs = _records(CLAMP, 4, spreads=(0.05, 0.2))
    q = np.concatenate([record_qpos(checker.model, r) for r in recs])
    fpos, fmat = checker.fast_poses(q)
    pos, mat = checker.poses(q)
    checker.data.qpos[:] = q[0]
    import mujoco

    mujoco.mj_kinematics(checker.model, checker.data)
    arm = checker.names.index("front_arm")
    k = np.arange(len(q))
    g, o = np.full(len(q), arm), np.ones(len(q), int)
    tight = checker.tight_bounds(fpos[k, arm], fmat[k, arm], g, o, np.full(len(q), -np.inf))
    d = np.array([checker._distance(pos[i, arm], mat[i, arm], arm, 1, 10.0) for i in k])
    apart = d > 0
    assert apart.sum() > 20 and (d < 0).any()
    assert np.all(tight <= d)
    assert np.abs(tight[apart] - d[apart]).max() < cl.BOUND_MARGIN_M + 1e-9
    calls = []
    here = type(checker)._distance
    monkeypatch.setattr(type(checker), "_distance", lambda self, *a: calls.append(a[2]) or here(self, *a))
    assert checker.paths(recs) == [checker.path(r) for r in recs]
    batch_calls = [calls.count(g) for g in range(len(checker.names))]
    calls.clear()
    monkeypatch.setattr(cl, "segment_box_distance", lambda a, *rest: np.full(len(a), -np.inf))  # the capsules' exact bound off
    assert checker.paths(recs) == [checker.path(r) for r in recs]
    assert batch_calls[arm] < calls.count(arm)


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
