"""The ID model over arrays (plir_twin.sim.batch_dynamics) against IDModel's mj_inverse, sample by sample."""

import numpy as np
import pytest

from plir_twin.params import Params
from plir_twin.plan.avoid import avoid
from plir_twin.resources import scenario_path
from plir_twin.scenario import load
from plir_twin.sim.batch_dynamics import BatchID, charges
from plir_twin.sim.dynamics import LIMITS, IDModel, charge
from plir_twin.sim.solver import solve

RTOL, ATOL = 1e-9, 1e-12  # relative, and N m / rad / m where a value is round-off about zero (a torque at rest)
KEYS = ("theta0", "tau_static", "tau_dynamic", "parts")


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)


def _random_states(idm, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = idm.kin.lower, idm.kin.upper
    return rng.uniform(lo, hi, (n, 4)), rng.normal(0.0, 2.0, (n, 4)), rng.normal(0.0, 20.0, (n, 4))


@pytest.mark.parametrize("gripper", ["front", "rear"])
@pytest.mark.parametrize("armature", [False, True])
def test_inverse_matches_mj_inverse_on_random_configurations(gripper, armature):
    idm = IDModel(Params(), gripper, include_armature=armature)
    q, qd, qdd = _random_states(idm, 500, seed=hash((gripper, armature)) % 1000)
    ref, got = idm.inverse(q, qd, qdd), BatchID(idm).inverse(q, qd, qdd)
    for k in KEYS:
        assert got[k].shape == ref[k].shape
        _close(got[k], ref[k])
    # the torques are not trivially equal: velocities and accelerations move them by newton metres
    assert np.abs(ref["tau_dynamic"]).max() > 1.0 and np.abs(ref["tau_static"]).max() > 5.0
    if armature:
        plain = IDModel(Params(), gripper).inverse(q, qd, qdd)
        assert np.abs(plain["tau_dynamic"] - ref["tau_dynamic"]).max() > 1.0  # the armature term is there and matched


@pytest.mark.parametrize("name", ["clamp.toml", "clamp_auto.toml", "jumper.toml", "tro_trajectory_1.toml", "ito_trajectory_1.toml"])
def test_evaluate_matches_the_id_model_on_the_bundled_scenarios(name):
    sc = load(scenario_path(name))
    if sc.avoidance.mode == "automatic":  # the demo's two passes, front then rear, as the planner makes them
        for m in avoid(sc):
            _evaluate_matches(m.gripper, m.record.command.trajectory)
    else:
        _evaluate_matches(sc.gripper, solve(sc).command.trajectory)


def _evaluate_matches(gripper, spline):
    idm = IDModel(Params(), gripper)
    ref, got = idm.evaluate(spline), BatchID(idm).evaluate([spline, spline])
    for g in got:
        for k in KEYS + ("battery_current", "speed_limit", "time_s", "theta_dddot"):
            _close(g[k], ref[k])
        for k in LIMITS:
            assert g["ratio"][k] == pytest.approx(ref["ratio"][k], rel=RTOL)
            assert g["factor"][k] == pytest.approx(ref["factor"][k], rel=RTOL)
        assert g["charge_C"] == pytest.approx(ref["charge_C"], rel=RTOL)
        assert g["charge_penalised_C"] == pytest.approx(ref["charge_penalised_C"], rel=RTOL)


def test_a_generation_of_different_candidates_is_each_candidate_alone():
    sc = load(scenario_path("clamp.toml"))
    idm = IDModel(Params(), sc.gripper)
    base = solve(sc).command.trajectory
    from plir_twin.trajectory.spline import scale_time

    splines = [scale_time(base, lam) for lam in (0.6, 0.9, 1.0, 1.3, 2.0)]  # 2.0 breaks the limits: J^P penalised
    got = BatchID(idm).evaluate(splines)
    assert len({len(g["time_s"]) for g in got}) == 5
    for s, g in zip(splines, got):
        ref = idm.evaluate(s)
        _close(g["tau_dynamic"], ref["tau_dynamic"])
        assert g["charge_penalised_C"] == pytest.approx(ref["charge_penalised_C"], rel=RTOL)
    assert got[-1]["charge_penalised_C"] > got[-1]["charge_C"] + 1.0


def test_a_joint_past_its_range_is_left_to_mj_inverse():
    """mj_inverse adds a limit's constraint force past the range: such a candidate is the IDModel's own result."""
    idm = IDModel()
    b = BatchID(idm)
    q = np.tile(idm.kin.home, (3, 1))
    q[1, 0] = idm.kin.upper[0] + 0.2
    assert b.limits_inactive(q.T).tolist() == [True, False, True]


def test_charges_of_stacked_candidates_are_eq_2_33_of_each():
    rng = np.random.default_rng(3)
    ts = [np.append(np.arange(n) * 0.015, (n - 1) * 0.015 + 0.007) for n in (5, 9, 2)]
    cur = [0.75 + rng.uniform(0, 3, len(t)) for t in ts]
    starts = np.concatenate([[0], np.cumsum([len(t) for t in ts])])
    got = charges(np.concatenate(ts), np.concatenate(cur), 0.75, starts)
    want = [charge(t, i, 0.75) for t, i in zip(ts, cur)]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_many_splines_of_mixed_knots_and_degrees_sample_as_scipy_evaluates_each():
    """plir_twin.trajectory.batch_spline against scipy's de Boor evaluation, spline by spline, on the ID model's grid."""
    from plir_twin.sim.dynamics import sample_times
    from plir_twin.trajectory.batch_spline import sample_many
    from plir_twin.trajectory.spline import approximate, interpolate, scale_time

    rng = np.random.default_rng(7)
    splines = []
    for n, degree in ((3, 5), (5, 3), (2, 5), (6, 5), (4, 3)):
        t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 0.9, n))])
        y = rng.uniform(-1.5, 1.5, (n + 1, 4))
        splines.append(interpolate(t, y, degree))
        splines.append(scale_time(approximate(t, y, degree), 1.7))
    starts, values, times = sample_many(splines, 0.015, 3)
    assert len(starts) == len(splines) + 1 and values.shape == (4, starts[-1], 4)
    for c, s in enumerate(splines):
        t = sample_times(float(s.t[-1]) - float(s.t[0]), 0.015)
        np.testing.assert_array_equal(times[starts[c]:starts[c + 1]], t)
        x = np.clip(t + s.t[0], s.t[0], s.t[-1])
        for nu in range(4):
            ref = s(x, nu)
            # 1e-9 relative; where a derivative crosses zero, round-off of its own scale (1e-12 of its largest value)
            np.testing.assert_allclose(values[nu, starts[c]:starts[c + 1]], ref, rtol=RTOL, atol=1e-12 * np.abs(ref).max())
        assert np.abs(s(x, 3)).max() > 1.0  # the jerk is not trivially zero


def test_a_generation_with_a_trajectory_past_the_work_limit_is_refused_before_it_is_sampled():
    from plir_twin import budget
    from plir_twin.exceptions import WorkLimitError
    from plir_twin.trajectory.spline import scale_time

    sc = load(scenario_path("clamp.toml"))
    base = solve(sc).command.trajectory
    b = BatchID(IDModel(Params(), sc.gripper))
    duration = float(base.t[-1] - base.t[0])
    with budget.raised(trajectory_s=duration * 2.0):
        assert len(b.evaluate([base, scale_time(base, 0.6)])) == 2  # 1.67 times the duration: within the limit
        with pytest.raises(WorkLimitError, match="trajectory limit"):
            b.evaluate([base, scale_time(base, 0.4)])  # 2.5 times: refused, whichever candidate it is


def test_a_candidate_s_charge_is_the_same_bits_alone_and_anywhere_in_a_batch():
    """Same inputs, same outputs: a candidate's J must not depend on which candidates share its batch (spacetime's
    two worker processes split a generation differently from one process). Found on clamp.toml: a 97-sample
    candidate's J moved by 2e-15 C between a batch of 6 and alone, np.add.reduceat grouping its pairwise sum over the
    boundary's zero; every length from 2 to 300 samples here, first, middle and last."""
    rng = np.random.default_rng(7)
    for n in range(2, 301):
        t = np.arange(n) * 0.015
        i = 0.75 + rng.uniform(0.0, 4.0, n)
        alone = charges(t, i, 0.75, [0, n])[0]
        other = rng.integers(2, 200)
        t2, i2 = np.arange(other) * 0.015, 0.75 + rng.uniform(0.0, 4.0, other)
        first = charges(np.r_[t, t2], np.r_[i, i2], 0.75, [0, n, n + other])[0]
        middle = charges(np.r_[t2, t, t2], np.r_[i2, i, i2], 0.75, [0, other, other + n, 2 * other + n])[1]
        last = charges(np.r_[t2, t], np.r_[i2, i], 0.75, [0, other, other + n])[1]
        assert alone == first == middle == last, n


def test_a_sample_is_the_same_whatever_chunk_it_falls_in():
    """The kernel runs in chunks of LANES samples with a short last chunk: one sample alone, or at any place of a
    longer call, gives the same numbers (bit for bit: the lanes do not interact), and agrees with mj_inverse."""
    from plir_twin.sim.batch_dynamics import LANES

    idm = IDModel()
    q, qd, qdd = _random_states(idm, LANES + 3, seed=11)
    b = BatchID(idm)
    whole = b.inverse(q, qd, qdd)
    for i in (0, LANES - 1, LANES, LANES + 2):
        one = b.inverse(q[i:i + 1], qd[i:i + 1], qdd[i:i + 1])
        for k in KEYS:
            np.testing.assert_array_equal(one[k][0], whole[k][i])
    ref = idm.inverse(q[-3:], qd[-3:], qdd[-3:])
    for k in KEYS:
        _close(whole[k][-3:], ref[k])
