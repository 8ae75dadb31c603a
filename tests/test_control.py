"""The on-board controller's building blocks (plir_twin.sim.control), checked against hand calculation.

Gains are Tables A.3/A.4 of the dissertation, typed in here (not read from params.py) so that a wrong
default would show; the frame period T = 15 ms is Section 2.4 / 5.2.2.
"""

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter

from plir_twin.params import Params
from plir_twin.sim.control import PID, draw, prefilter, quantise

T = 0.015
ARM = dict(kp=364.28, ti=0.56, td=0.13, alpha=0.1)  # Table A.3
CORE = dict(kp=28.41, ti=0.19, td=0.47, alpha=0.034)  # Table A.4
JOINTS = ("gripper", "rear_arm", "core", "front_arm")


def _pid(g, limit=1e9, **kw):
    a = lambda v: np.array([[float(v)]])  # noqa: E731
    return PID(a(g["kp"]), a(g["ti"]), a(g["td"]), a(g["alpha"]), a(limit), T, **kw)


def _expected_step(g, frames, e=1.0):
    """u_k = k_p (x_k + I_k) for a step of the error from 0 to e at k = 0, computed independently of
    plir_twin: the lead (s T_d + 1)/(s alpha T_d + 1) discretised by scipy's Tustin rule, the integral
    I_k = I_{k-1} + T/T_i x_k (backward Euler) as a cumulative sum."""
    num, den, _ = cont2discrete(([g["td"], 1.0], [g["alpha"] * g["td"], 1.0]), T, method="bilinear")
    x = lfilter(np.ravel(num), np.ravel(den), np.full(frames, e))
    return g["kp"] * (x + np.cumsum(T / g["ti"] * x))


def test_from_params_reads_tables_a3_a4():
    pid = PID.from_params([Params()], JOINTS)
    np.testing.assert_array_equal(pid.kp, [[364.28, 364.28, 28.41, 364.28]])
    np.testing.assert_array_equal(pid.ti, [[0.56, 0.56, 0.19, 0.56]])
    np.testing.assert_array_equal(pid.td, [[0.13, 0.13, 0.47, 0.13]])
    np.testing.assert_array_equal(pid.alpha, [[0.1, 0.1, 0.034, 0.1]])
    assert pid.period_s == 0.015


@pytest.mark.parametrize("gains", [ARM, CORE], ids=["table_a3", "table_a4"])
def test_step_response_is_the_difference_equation(gains):
    pid = _pid(gains)
    got = np.array([pid(np.array([[1.0]]))[0, 0] for _ in range(200)])
    np.testing.assert_allclose(got, _expected_step(gains, 200), rtol=1e-12)


def test_first_samples_of_the_arm_step_by_hand():
    """Tustin lead c0 = (T + 2 T_d)/(T + 2 alpha T_d) = 0.275/0.041 for Table A.3; u_0 = k_p c0 (1 + T/T_i)."""
    pid = _pid(ARM)
    c0 = 0.275 / 0.041
    c1 = (0.015 - 0.26) / 0.041
    d1 = (0.015 - 0.026) / 0.041
    x0 = c0
    x1 = c0 + c1 - d1 * x0
    u0 = pid(np.array([[1.0]]))[0, 0]
    u1 = pid(np.array([[1.0]]))[0, 0]
    assert u0 == pytest.approx(364.28 * x0 * (1 + 0.015 / 0.56), rel=1e-12)
    assert u0 == pytest.approx(2508.79, abs=0.01)  # 364.28 x 6.70732 x 1.02679
    assert u1 == pytest.approx(364.28 * (x1 + 0.015 / 0.56 * (x0 + x1)), rel=1e-12)


@pytest.mark.parametrize("gains", [ARM, CORE], ids=["table_a3", "table_a4"])
def test_lead_has_unit_dc_gain_and_the_integral_ramps(gains):
    """Held constant error e: the lead's output settles at e, so u_k - u_{k-1} -> k_p T/T_i e."""
    e = 0.01
    pid = _pid(gains)
    u = np.array([pid(np.array([[e]]))[0, 0] for _ in range(3000)])
    slope = gains["kp"] * T / gains["ti"] * e
    assert u[-1] - u[-2] == pytest.approx(slope, rel=1e-9)
    assert pid.x_prev[0, 0] == pytest.approx(e, rel=1e-9)


def test_reset_is_the_steady_state_of_a_constant_error():
    pid = _pid(ARM)
    pid.reset(np.array([[0.02]]))
    u = pid(np.array([[0.02]]))[0, 0]
    # lead output equals its input at steady state; the integral holds one step T/T_i x
    assert u == pytest.approx(364.28 * 0.02 * (1 + 0.015 / 0.56), rel=1e-12)


def test_anti_windup_clamps_the_integral_current():
    """Constant error 0.01 rad on the arm with the 12 A clamp: u -> k_p e + 12 A = 3.6428 + 12 A."""
    pid = _pid(ARM, limit=12.0)
    for _ in range(4000):
        u = pid(np.array([[0.01]]))[0, 0]
    assert u == pytest.approx(364.28 * 0.01 + 12.0, rel=1e-9)
    for _ in range(4000):
        u = pid(np.array([[-0.01]]))[0, 0]
    assert u == pytest.approx(-364.28 * 0.01 - 12.0, rel=1e-9)


def test_integrator_switches_off_at_the_setpoint_and_stays_off():
    pid = _pid(ARM, integrator_off_at_setpoint=True, setpoint_tolerance=0.01)
    small = np.array([[0.005]])
    pid(small, holding=False)
    integral_moving = pid.integral.copy()
    assert integral_moving[0, 0] > 0  # still integrating while the reference moves
    pid(small, holding=True)  # held and within tolerance: switched off from this frame
    frozen = pid.integral.copy()
    np.testing.assert_array_equal(frozen, integral_moving)
    for _ in range(50):
        pid(np.array([[0.05]]), holding=True)  # a later, larger error does not switch it back on
    np.testing.assert_array_equal(pid.integral, frozen)


def test_batch_rows_are_independent_controllers():
    """A (2, 2) batch: each element follows its own gains exactly as a 1 x 1 controller does."""
    g = [[ARM, CORE], [CORE, ARM]]
    a = lambda key: np.array([[row[0][key], row[1][key]] for row in g])  # noqa: E731
    pid = PID(a("kp"), a("ti"), a("td"), a("alpha"), np.full((2, 2), 1e9), T)
    errors = np.array([[1.0, 0.5], [-0.3, 2.0]])
    out = np.array([pid(errors) for _ in range(40)])
    for i in range(2):
        for j in range(2):
            np.testing.assert_allclose(out[:, i, j], _expected_step(g[i][j], 40, errors[i, j]), rtol=1e-12)


# --------------------------------------------------------------------------- prefilter


def test_prefilter_step_is_the_sampled_continuous_response():
    """40/(s + 40) of a held unit step that starts at frame 1: y(kT) = 1 - exp(-40 (k - 1) T) for k >= 1."""
    r = np.zeros((60, 1))
    r[1:] = 1.0
    y = prefilter(r, 40.0, T)[:, 0]
    k = np.arange(60)
    expected = np.where(k >= 1, 1.0 - np.exp(-40.0 * (k - 1) * T), 0.0)
    np.testing.assert_allclose(y, expected, atol=1e-14)


def test_prefilter_has_unit_dc_gain_and_starts_at_rest():
    r = np.full((400, 3), [0.3, -1.2, 2.0])
    np.testing.assert_allclose(prefilter(r, 40.0, T), r, rtol=1e-14)
    step = np.vstack([np.full((1, 2), 0.5), np.full((400, 2), [1.5, -2.5])])
    y = prefilter(step, np.array([40.0, 10.0]), T)
    np.testing.assert_array_equal(y[0], [0.5, 0.5])
    np.testing.assert_allclose(y[-1], [1.5, -2.5], rtol=1e-9)


def test_prefilter_bandwidth_per_column():
    """Columns with different bandwidths (a batch of parameter sets) each get their own pole exp(-w T)."""
    r = np.zeros((30, 2))
    r[1:] = 1.0
    y = prefilter(r, np.array([40.0, 10.0]), T)
    for col, w in enumerate((40.0, 10.0)):
        assert y[5, col] == pytest.approx(1 - math.exp(-w * 4 * T), rel=1e-12)


# --------------------------------------------------------------------------- quantise


def test_current_adc_10_bits_over_20_A():
    """LSB = 20 A / 1024 = 0.01953125 A; levels -10 + n LSB, n = 0..1023; nearest level, clipped."""
    lsb = 20.0 / 1024
    q = lambda v: float(quantise(np.array(v), -10.0, 20.0, 10))  # noqa: E731
    assert q(0.0) == 0.0
    assert q(0.03) == 2 * lsb  # 0.03 is 0.0105 above one LSB, 0.0091 below two
    assert q(0.009) == 0.0 and q(0.01) == lsb
    assert q(-0.03) == -2 * lsb
    assert q(100.0) == -10.0 + 1023 * lsb == 9.98046875
    assert q(-100.0) == -10.0


def test_angle_adc_12_bits_error_is_at_most_half_an_lsb():
    span = 5.236
    lsb = span / 4096
    v = np.linspace(-2.5, 2.5, 10001)
    out = quantise(v, -span / 2, span, 12)
    assert np.max(np.abs(out - v)) <= lsb / 2 + 1e-15
    counts = (out + span / 2) / lsb
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # every output is a level
    assert len(np.unique(np.round(counts))) == pytest.approx(5.0 / lsb, abs=2)


def test_quantise_broadcasts_per_simulation_ranges():
    out = quantise(np.array([[0.3], [0.3]]), np.array([[-1.0], [-2.0]]), np.array([[2.0], [4.0]]), np.array([[2], [1]]))
    # 2 bits over [-1, 1]: LSB 0.5 -> 0.5; 1 bit over [-2, 2]: LSB 2, levels -2, 0 -> 0
    np.testing.assert_array_equal(out, [[0.5], [0.0]])


# --------------------------------------------------------------------------- draws


def _draw(seeds, frames=500):
    n = len(seeds)
    return draw(seeds, frames, 4, np.full(n, 0.0003), np.full(n, 0.05), np.full(n, 0.2), np.full(n, 5.0))


def test_same_seed_same_draws_other_seed_other_draws():
    a, b, c = _draw([7]), _draw([7]), _draw([8])
    for name in ("angle_noise", "current_noise", "drop", "drop_joint", "spike"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert not np.array_equal(getattr(a, name), getattr(c, name)), name


def test_a_simulations_draws_do_not_depend_on_its_batch():
    alone = _draw([5], 120)
    batch = draw([9, 5], np.array([300, 120]), 4, np.array([0.1, 0.0003]), np.array([1.0, 0.05]),
                 np.array([0.5, 0.2]), np.array([1.0, 5.0]))
    for name in ("angle_noise", "current_noise", "drop", "drop_joint", "spike"):
        np.testing.assert_array_equal(getattr(batch, name)[:120, 1], getattr(alone, name)[:, 0])
        assert not np.any(getattr(batch, name)[120:, 1])  # past its own frames: zeros


def test_draw_statistics_follow_the_arguments():
    d = _draw([2012], 20000)
    assert np.std(d.angle_noise) == pytest.approx(0.0003, rel=0.03)
    assert np.std(d.current_noise) == pytest.approx(0.05, rel=0.03)
    assert np.mean(d.drop) == pytest.approx(0.2, abs=0.01)
    assert d.drop_joint.min() == 0 and d.drop_joint.max() == 3
    assert np.all(np.abs(d.spike) <= 5.0) and np.abs(d.spike).max() > 4.9
