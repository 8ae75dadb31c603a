"""The compiled pieces of the ID model over arrays, alone: the vectorised sine and cosine, the welded bodies, the
branch-free limit checks (plir_twin.sim.batch_dynamics, plir_twin.sim.batch_limits)."""

import math

import numpy as np
import pytest

from plir_twin.params import Params
from plir_twin.sim.batch_dynamics import LANES, BatchID, _angles
from plir_twin.sim.batch_limits import analyse_limits_batch
from plir_twin.sim.dynamics import IDModel, analyse_limits


def _sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin x and 1 - cos x through the kernel's _angles, in chunks of LANES."""
    s, c1 = np.empty(len(x)), np.empty(len(x))
    row, buf = np.empty(4 * LANES), np.empty(LANES)
    for c0 in range(0, len(x), LANES):
        n = min(LANES, len(x) - c0)
        q = np.zeros((n, 4))
        q[:, 1] = x[c0:c0 + n]
        _angles(q, 0, n, 2, 0.0, buf, row)
        s[c0:c0 + n], c1[c0:c0 + n] = row[:n], row[LANES:LANES + n]
    return s, c1


def test_the_polynomial_sine_and_cosine_are_libm_s_to_an_ulp_and_libm_s_far_out():
    rng = np.random.default_rng(5)
    quarter = np.arange(-40, 41) * (math.pi / 4)  # the reduction's boundaries, and either side of them
    x = np.concatenate([rng.uniform(-7.0, 7.0, 2000), rng.uniform(-3e5, 3e5, 300), quarter, quarter + 1e-12, quarter - 1e-12,
                        [0.0, -0.0, 1e-300, -1e-12, 2.0 ** 19 - 1.0]])
    s, c1 = _sincos(x)
    want_s = np.array([math.sin(v) for v in x])
    want_c1 = np.array([1.0 - math.cos(v) for v in x])
    # sin: an ulp of 1 at most (the results lie in [-1, 1]); 1 - cos as the pass uses it, to the same
    assert np.abs(s - want_s).max() <= 2.3e-16
    assert np.abs(c1 - want_c1).max() <= 4.5e-16
    assert np.abs(s - want_s).max() > 0.0  # not libm itself: the polynomials are what ran
    far = np.array([1e6, -3.7e7, 1e300, np.inf, -np.inf, np.nan])  # past 2^19 rad, or not finite: libm, bit for bit
    s, c1 = _sincos(far)
    with np.errstate(invalid="ignore"):
        np.testing.assert_array_equal(s, np.sin(far))
        np.testing.assert_array_equal(c1, 1.0 - np.cos(far))


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_the_gripper_without_a_joint_is_welded_to_its_arm_and_the_site_still_matches(gripper):
    idm = IDModel(Params(), gripper)
    b = BatchID(idm)
    m = idm.model
    assert len(b._topo) == m.nbody - 1  # the detached gripper's body (no joint) merged into its arm
    assert b._body[:, 48].sum() == pytest.approx(m.body_mass.sum(), rel=1e-15)  # C_M: no mass lost
    rng = np.random.default_rng(9)
    q = rng.uniform(idm.kin.lower, idm.kin.upper, (50, 4))
    qd, qdd = rng.normal(0.0, 2.0, (50, 4)), rng.normal(0.0, 20.0, (50, 4))
    got, ref = b.inverse(q, qd, qdd), idm.inverse(q, qd, qdd)
    np.testing.assert_allclose(got["parts"][:, 5], ref["parts"][:, 5], rtol=1e-9, atol=1e-12)  # the site on the welded body
    np.testing.assert_allclose(got["tau_dynamic"], ref["tau_dynamic"], rtol=1e-9, atol=1e-12)  # its inertia, carried by the arm


def test_the_branch_free_limit_checks_are_analyse_limits_on_every_branch():
    """Samples on each side of every choice of eqs. 2.19 and 2.21-2.30: torques of either sign and zero (the dynamic
    allowance), no current (A = 0), currents past stall (b <= 0, moving and at rest), at rest, and ordinary ones."""
    lim = IDModel(Params()).limits
    stall = lim.supply_voltage[0] / lim.resistance[0] * lim.motor_constant[0] * lim.gear[0]  # torque at the stall current
    ts = np.array([3.0, -3.0, 3.0, 0.0, 0.0, 2.0, 1.5 * stall, 1.5 * stall, -0.2, 5.0, 0.0, 1e-3])
    td = np.array([1.0, 1.0, -1.0, 2.0, 0.0, 0.0, 0.1, 0.1, 0.3, -5.0, -0.0, 1e-3])
    w = np.array([0.5, -1.0, 0.0, 2.0, 3.0, 0.0, 1.0, 0.0, -4.0, 0.7, 0.0, 1e-9])
    n = len(ts)
    tau_s, tau_d, speed = (np.tile(a[:, None], (1, 4)) * np.array([1.0, 0.7, -1.3, 0.4]) for a in (ts, td, w))
    cands = [(0, 4), (4, 8), (8, n), (0, n)]
    rows = np.concatenate([np.arange(a, b) for a, b in cands])
    starts = np.concatenate([[0], np.cumsum([b - a for a, b in cands])])
    got = analyse_limits_batch(tau_s[rows], tau_d[rows], speed[rows], lim, starts)
    assert np.isinf(got["speed_limit"]).sum() == 0 and (got["speed_limit"] <= 0.0).any()  # past stall: b <= 0 is there
    for c, (a, b) in enumerate(cands):
        ref = analyse_limits(tau_s[a:b], tau_d[a:b], speed[a:b], lim)
        seg = slice(starts[c], starts[c + 1])
        np.testing.assert_array_equal(got["current"][seg], ref["current"])
        np.testing.assert_array_equal(got["speed_limit"][seg], ref["speed_limit"])
        # the battery current sums I_C and the joints' currents in another order (round-off): its ratio to an ulp
        np.testing.assert_allclose(got["battery_current"][seg], ref["battery_current"], rtol=1e-15)
        assert got["ratio"]["current"][c] == pytest.approx(ref["ratio"]["current"], rel=1e-15)
        for k in ("torque", "speed"):  # the same operations on each sample, whichever branch: the same bits
            assert got["ratio"][k][c] == ref["ratio"][k], (c, k)
            assert got["factor"][k][c] == ref["factor"][k], (c, k)
    assert got["ratio"]["speed"][3] > 1.0 and got["factor"]["torque"][3] > 1.0  # the whole set breaks both limits
