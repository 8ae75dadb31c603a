"""The linearised actuator model, the discrete loop and its margins (plir_twin.identify.design), checked against
textbook loops with closed-form margins, against control.py's own difference equations and against
closed-form expressions of the Table A.1-A.4 loops."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter, tf2ss

from plir_twin.identify.design import (
    Controller,
    Loop,
    StepMetrics,
    actuator_model,
    backlash_describing_function,
    margins,
    prefilter_discrete,
)
from plir_twin.params import Params
from plir_twin.sim import control

T = 0.015


@pytest.fixture(scope="module")
def arm_loop():
    return Loop.from_params(Params(), "rear_arm", discrete=False)


@pytest.fixture(scope="module")
def core_loop():
    return Loop.from_params(Params(), "core", discrete=False)


# ----------------------------------------------------------------------- textbook margins


def test_margins_of_second_order_loop_match_closed_form():
    """L = 1/(s(s+1)): |L| = 1 at w^2 = (sqrt5 - 1)/2, PM = 90 - atan(w_c); the phase never reaches -180."""
    L = lambda w: 1.0 / ((1j * w) * (1j * w + 1.0))  # noqa: E731
    m = margins(L, 1e-3, 1e3)
    wc = math.sqrt((math.sqrt(5.0) - 1.0) / 2.0)
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-10)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(math.atan(wc)), abs=1e-8)  # 51.827 deg
    assert m.phase_margin_deg == pytest.approx(51.827, abs=1e-3)
    assert math.isinf(m.gain_margin_db) and math.isnan(m.phase_crossover_rad_s)


def test_margins_of_third_order_loop_match_closed_form():
    """L = 2/(s(s+1)(s+2)): phase -180 at w = sqrt2 where |L| = 2/6, GM = 20 log10 3; |L| = 1 where
    x^3 + 5x^2 + 4x - 4 = 0 (x = w^2), PM = 90 - atan(w) - atan(w/2)."""
    L = lambda w: 2.0 / ((1j * w) * (1j * w + 1.0) * (1j * w + 2.0))  # noqa: E731
    m = margins(L, 1e-3, 1e3)
    assert m.phase_crossover_rad_s == pytest.approx(math.sqrt(2.0), rel=1e-10)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(3.0), abs=1e-9)
    x = max(r.real for r in np.roots([1.0, 5.0, 4.0, -4.0]) if abs(r.imag) < 1e-12 and r.real > 0)
    wc = math.sqrt(x)
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(math.atan(wc) + math.atan(wc / 2)), abs=1e-7)
    assert m.delay_margin_s == pytest.approx(math.radians(m.phase_margin_deg) / wc)


def test_margins_of_discrete_integrator_match_closed_form():
    """L(z) = K/(z - 1): |L| = K/(2 sin(wT/2)), angle = -90 - wT/2 deg. Crossover w_c = (2/T) asin(K/2),
    PM = 90 - w_c T/2; the phase reaches -180 at the Nyquist frequency where |L| = K/2: GM = 20 log10(2/K)."""
    K = 0.5
    b, a = np.array([0.0, K]), np.array([1.0, -1.0])
    L = lambda w: np.polyval(b[::-1], np.exp(-1j * w * T)) / np.polyval(a[::-1], np.exp(-1j * w * T))  # noqa: E731
    m = margins(L, 1e-2, math.pi / T, nyquist=True)
    wc = 2.0 / T * math.asin(K / 2)
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-10)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(wc * T / 2), abs=1e-8)
    assert m.phase_crossover_rad_s == pytest.approx(math.pi / T)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(2 / K), abs=1e-9)


# ----------------------------------------------------------------------- discretisation = control.py


@pytest.mark.parametrize("joint", ["rear_arm", "core"])
def test_discrete_pid_transfer_function_is_control_pid(joint):
    """The same error sequence through control.PID (anti-windup clamp out of reach) and through C(z)."""
    p = Params()
    c = Controller.from_params(p, joint)
    pid = control.PID(np.array([[c.kp]]), np.array([[c.ti]]), np.array([[c.td]]), np.array([[c.alpha]]), np.array([[1e12]]), T)
    pid.reset(np.zeros((1, 1)))
    e = np.random.default_rng(7).normal(0.0, 0.01, 400)
    u_pid = np.array([pid(np.array([[x]]))[0, 0] for x in e])
    b, a = c.discrete()
    u_tf = lfilter(b, a, e)
    assert np.max(np.abs(u_tf - u_pid)) < 1e-9 * np.max(np.abs(u_pid))
    assert np.max(np.abs(u_pid)) > 1.0  # the sequence exercised the controller


def test_discrete_prefilter_is_control_prefilter():
    r = np.concatenate([np.zeros(5), np.ones(40), 0.3 * np.ones(20)])
    ref = control.prefilter(r[:, None], 40.0, T)[:, 0]
    b, a = prefilter_discrete(40.0, T)
    assert np.max(np.abs(lfilter(b, a, r) - ref)) < 1e-14
    # exact for a held input: the continuous 40/(s+40) step response at the frames, one frame late
    k = np.arange(1, 41)
    assert ref[5 + k] == pytest.approx(1.0 - np.exp(-40.0 * T * k), abs=1e-12)


def test_continuous_pid_is_eq_5_1(arm_loop):
    c = arm_loop.controller
    w = np.array([0.5, 3.0, 24.0, 200.0])
    s = 1j * w
    expected = c.kp * (s * c.ti + 1) / (s * c.ti) * (s * c.td + 1) / (s * c.td * c.alpha + 1)
    num, den = c.continuous()
    assert np.polyval(num, s) / np.polyval(den, s) == pytest.approx(expected, rel=1e-12)
    w_m, ph_m = c.lead_max_phase
    lead = lambda x: (1j * x * c.td + 1) / (1j * x * c.td * c.alpha + 1)  # noqa: E731
    grid = np.geomspace(1, 1000, 20001)
    assert grid[np.argmax(np.angle(lead(grid)))] == pytest.approx(w_m, rel=1e-3)
    assert math.degrees(np.angle(lead(w_m))) == pytest.approx(ph_m, abs=1e-9)


# ----------------------------------------------------------------------- plant


def test_plant_parameters_are_tables_a1_a2_reflected_through_the_gear():
    arm = actuator_model(Params(), "rear_arm")
    assert arm.torque_constant == pytest.approx(0.019 * 488)
    assert arm.reflected_armature == pytest.approx(2.0e-5 * 488**2)
    assert arm.damping == pytest.approx(5.71e-5 * 488**2)
    assert arm.current_lag_s == pytest.approx(6.84e-4 / 1.0)
    core = actuator_model(Params(), "core")
    assert core.torque_constant == pytest.approx(0.007 * 516)
    assert core.reflected_armature == pytest.approx(4.4e-6 * 516**2)
    assert core.damping == pytest.approx(2.2e-6 * 516**2)
    # the core joint's axis is vertical at home: gravity gives no torque about it, and the core's link inertia is small
    assert core.static_torque_Nm == pytest.approx(0.0, abs=1e-9)
    assert 0.0 < core.link_inertia < 0.05 * core.reflected_armature
    # an arm joint carries the distal links: a link inertia of tenths of kg m^2 (Figure 2.3 masses at ~0.3 m)
    assert 0.1 < arm.link_inertia < 1.0


def test_link_inertia_is_the_inertia_about_the_joint_axis():
    """Core joint at home: the distal half (core_front + front arm + front gripper) about the vertical axis;
    check against the parallel-axis sum from the rigid model's body inertias and centres of mass."""
    import mujoco

    from plir_twin.model.kinematics import Kinematics
    from plir_twin.model.mjcf import build_model

    p = Params()
    kin = Kinematics(p)
    m = build_model(p, "front", rigid=True, scene=False)
    d = mujoco.MjData(m)
    for name, v in zip(("line_rotation", *kin.joints), kin.full(kin.home)):
        d.qpos[m.joint(name).qposadr[0]] = v
    mujoco.mj_forward(m, d)
    j = m.joint("core")
    axis, anchor = d.xaxis[j.id], d.xanchor[j.id]
    total = 0.0
    for body in ("core_front", "front_arm", "front_gripper"):
        b = m.body(body).id
        R = d.ximat[b].reshape(3, 3)
        I_world = R @ np.diag(m.body_inertia[b]) @ R.T
        r = d.xipos[b] - anchor
        r_perp = r - axis * (r @ axis)
        total += axis @ I_world @ axis + m.body_mass[b] * (r_perp @ r_perp)
    assert actuator_model(p, "core").link_inertia == pytest.approx(total, rel=1e-9)


def test_zoh_plant_of_a_double_integrator_is_the_textbook_one():
    """k/(J s^2) held over T: k T^2 / (2 J) (z + 1)/(z - 1)^2."""
    base = actuator_model(Params(), "rear_arm")
    m = replace(base, damping=0.0, stiffness=0.0, current_lag_s=0.0, delay_frames=0)
    w = np.array([1.0, 5.0, 22.0, 100.0])
    z = np.exp(1j * w * T)
    expected = m.torque_constant * T**2 / (2 * m.inertia) * (z + 1) / (z - 1) ** 2
    assert m.discrete_response(w) == pytest.approx(expected, rel=1e-9)
    assert m.response(w) == pytest.approx(m.torque_constant / (m.inertia * (1j * w) ** 2), rel=1e-12)
    delayed = replace(m, delay_frames=1)
    assert delayed.discrete_response(w) == pytest.approx(expected / z, rel=1e-9)


def test_backlash_describing_function_matches_a_simulated_play_operator():
    """Fundamental of a play operator's output over one steady cycle, from the time series."""
    gap = 0.033
    h = gap / 2
    th = np.linspace(0.0, 4 * math.pi, 80001)[:-1]
    for A in (0.02, 0.03, 0.05, 0.2):
        x = A * np.sin(th)
        y = np.empty_like(x)
        y[0] = x[0] - h  # at the start the link is pushed up along the lower flank
        for k in range(1, len(x)):
            y[k] = min(max(y[k - 1], x[k] - h), x[k] + h)
        half = len(th) // 2  # second cycle: steady
        t2, y2 = th[half:], y[half:]
        a1 = 2 * np.mean(y2 * np.sin(t2))
        b1 = 2 * np.mean(y2 * np.cos(t2))
        N = backlash_describing_function(A, gap)
        assert N.real == pytest.approx(a1 / A, abs=2e-4)
        assert N.imag == pytest.approx(b1 / A, abs=2e-4)
    assert backlash_describing_function(1e3, gap) == pytest.approx(1.0, abs=1e-4)
    assert backlash_describing_function(0.5 * h, gap) == 0.0


# ----------------------------------------------------------------------- the Table A.3/A.4 loops


@pytest.mark.parametrize("joint", ["rear_arm", "core"])
def test_continuous_margins_of_table_loops_from_explicit_formula(joint):
    """|C P| = 1 and the phase margin, from eq. 5.1 and P(s) written out (not design.py's polynomials)."""
    loop = Loop.from_params(Params(), joint, discrete=False)
    c, pl = loop.controller, loop.plant
    m = loop.margins()

    def L(w):
        s = 1j * w
        C = c.kp * (s * c.ti + 1) / (s * c.ti) * (s * c.td + 1) / (s * c.td * c.alpha + 1)
        P = pl.torque_constant / ((pl.inertia * s**2 + pl.damping * s + pl.stiffness) * (pl.current_lag_s * s + 1))
        return C * P

    wc = m.gain_crossover_rad_s
    assert abs(L(wc)) == pytest.approx(1.0, abs=1e-9)
    assert m.phase_margin_deg == pytest.approx(180.0 + math.degrees(np.angle(L(wc))), abs=1e-7)
    assert len(m.gain_crossings) == 1
    # the upper gain margin is where the phase is -180: L is real and negative there
    val = L(m.phase_crossover_rad_s)
    assert val.real < 0 and abs(val.imag) < 1e-9 * abs(val)
    assert m.gain_margin_db == pytest.approx(-20 * math.log10(abs(val)), abs=1e-7)


@pytest.mark.parametrize("joint", ["rear_arm", "core"])
@pytest.mark.parametrize("discrete", [False, True])
def test_gain_margins_are_where_the_closed_loop_goes_unstable(joint, discrete):
    """Scale k_p by the margin: just inside it the closed-loop poles are stable, just outside they are not."""
    loop = Loop.from_params(Params(), joint, discrete=discrete)
    m = loop.margins()
    assert loop.stable
    for gm in (m.gain_margin_db, m.lower_gain_margin_db):
        assert math.isfinite(gm)
        k = 10 ** (gm / 20)
        inside = replace(loop, controller=replace(loop.controller, kp=loop.controller.kp * k * (1 - 1e-4 * np.sign(gm))))
        outside = replace(loop, controller=replace(loop.controller, kp=loop.controller.kp * k * (1 + 1e-4 * np.sign(gm))))
        assert inside.stable and not outside.stable


@pytest.mark.parametrize("joint", ["rear_arm", "core"])
def test_discrete_loop_loses_the_hold_lag_at_crossover(joint):
    """At 15 ms the ZOH lags by w T/2: the discrete phase margin is the continuous one less about w_c T/2
    (the Tustin lead's frequency warping costs a few degrees more)."""
    c = Loop.from_params(Params(), joint, discrete=False)
    d = c.with_discrete(True)
    mc, md = c.margins(), d.margins()
    assert md.gain_crossover_rad_s == pytest.approx(mc.gain_crossover_rad_s, rel=0.05)
    zoh = math.degrees(md.gain_crossover_rad_s * T / 2)
    assert 0.0 < (mc.phase_margin_deg - md.phase_margin_deg) - zoh < 4.0


def test_one_frame_delay_destabilises_the_arm_loop():
    """control.py: with controller.delay_frames = 1 the Table A.3 arm loop is unstable (largest pole ~1.19)."""
    p = Params().replace({"controller.delay_frames": 1})
    d = Loop.from_params(p, "rear_arm", discrete=True)
    assert not d.stable
    assert np.abs(d.closed_loop_poles()).max() == pytest.approx(1.19, abs=0.02)
    assert np.abs(Loop.from_params(Params(), "rear_arm", discrete=True).closed_loop_poles()).max() == pytest.approx(0.974, abs=0.002)


def test_discrete_step_is_the_simulated_difference_equations(core_loop):
    """Loop.step (transfer functions) against a frame-by-frame run of control.prefilter, control.PID and the
    plant's state-space ZOH model: the loop the twin runs, without friction."""
    d = core_loop.with_discrete(True)
    pl, c = d.plant, d.controller
    num, den = pl.continuous()
    A, B, C, D = tf2ss(num, den)
    Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, D), T, method="zoh")
    K = 100
    r = np.full(K, 0.05)
    r[0] = 0.0  # at rest before the step reaches the controller
    rf = control.prefilter(r[:, None], 40.0, T)[:, 0]
    pid = control.PID(np.array([[c.kp]]), np.array([[c.ti]]), np.array([[c.td]]), np.array([[c.alpha]]), np.array([[1e12]]), T)
    pid.reset(np.zeros((1, 1)))
    x = np.zeros((A.shape[0], 1))
    y = np.zeros(K)
    for k in range(K):
        y[k] = (Cd @ x)[0, 0]
        u = pid(np.array([[rf[k] - y[k]]]))[0, 0]
        x = Ad @ x + Bd * u
    t, ys = d.step((K - 2) * T, size=0.05)
    assert np.max(np.abs(ys[: K - 1] - y[1:])) < 1e-9  # the simulated step reaches the controller one frame later
    assert np.max(np.abs(y)) > 0.05  # it moved (and overshot)


def test_continuous_step_settles_at_the_step_and_has_the_closed_loop_bandwidth(arm_loop):
    t, y = arm_loop.step(3.0, size=0.2)
    s = StepMetrics.of(t, y, 0.2)
    assert y[-1] == pytest.approx(0.2, rel=1e-3)  # integral action: no steady-state error
    assert 0.0 < s.rise_time_s < 0.2
    bw = arm_loop.bandwidth_rad_s(prefilter=True)
    assert abs(arm_loop.closed_loop(np.array([bw]))[0]) == pytest.approx(10 ** (-3 / 20), rel=1e-9)
    assert abs(arm_loop.closed_loop(np.array([1e-3]))[0]) == pytest.approx(1.0, rel=1e-3)


def test_step_metrics_of_a_first_order_response():
    """1 - exp(-t/tau): rise time tau ln 9, no overshoot, 2% settling at tau ln 50."""
    tau = 0.1
    t = np.linspace(0.0, 2.0, 200001)
    s = StepMetrics.of(t, 1 - np.exp(-t / tau), 1.0)
    assert s.rise_time_s == pytest.approx(tau * math.log(9.0), abs=1e-5)
    assert s.overshoot_pct == 0.0
    assert s.settling_time_s == pytest.approx(tau * math.log(50.0), abs=1e-4)
