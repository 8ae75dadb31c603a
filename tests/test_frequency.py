"""Sine-sweep identification (plir_twin.identify.frequency): the fit and the estimate on known linear systems, the
log path, and the twin's sweep against the linearised model (plir_twin.identify.design)."""

import math

import numpy as np
import pytest

from plir_twin.exceptions import IdentificationError
from plir_twin.identify import frequency as fr
from plir_twin.identify.design import actuator_model
from plir_twin.params import Params
from plir_twin.sim.logs import LabLog

T = 0.015


def test_default_sweep_covers_section_5_3_2_with_whole_cycles():
    sw = fr.sine_sweep("rear_arm")
    w = sw.frequencies_rad_s
    assert w[0] == pytest.approx(2.2) and w[-1] == pytest.approx(22.0) and len(w) == 9
    assert np.allclose(np.diff(np.log(w)), math.log(10) / 8)
    assert sw.amplitudes_rad == pytest.approx(np.minimum(0.1, 0.3 / w))
    for s in sw.segments:
        period = 2 * math.pi / s.frequency_rad_s
        assert (s.end_s - s.start_s) / period == pytest.approx(round((s.end_s - s.start_s) / period), abs=1e-9)
        assert s.fit_start_s - s.start_s >= max(1.0, period) - 1e-9  # settling discarded
        assert s.end_s - s.fit_start_s >= max(1.0, 2 * period) - 1e-9  # at least 1 s and two cycles fitted
    # the reference is continuous: every segment starts and ends at phase zero
    edges = np.array([s.end_s for s in sw.segments[:-1]])
    assert np.abs(sw.offset_angle(edges - 1e-9)).max() < 1e-6
    ref = sw.reference()
    assert ref.duration_s == pytest.approx(sw.duration_s)
    assert np.abs(np.diff(ref.waypoint_q[:, 1])).max() < 0.3 * 0.005 * 1.01  # velocity amplitude 0.3 rad/s, 5 ms samples
    assert np.all(ref.waypoint_q[:, [0, 2, 3]] == ref.waypoint_q[0, [0, 2, 3]])  # only the swept joint moves


def test_fit_phasor_recovers_a_sinusoid_under_offset_drift_and_noise():
    rng = np.random.default_rng(3)
    t = np.arange(0, 3.0, T)
    w = 4.0
    X = 0.2 * np.exp(1j * math.radians(-35.0))
    x = 1.3 + 0.05 * t + np.real(X * np.exp(1j * w * t)) + rng.normal(0, 0.01, len(t))
    got, explained = fr.fit_phasor(t, x, w)
    assert abs(got) == pytest.approx(0.2, rel=0.01)
    assert math.degrees(np.angle(got)) == pytest.approx(-35.0, abs=0.5)
    assert 0.99 < explained < 1.0
    assert fr.fit_phasor(t, rng.normal(0, 1, len(t)), w)[1] < 0.05  # noise alone: nothing explained


def _first_order_log(sweep, start_s, a=0.9, b=0.05, seed=None):
    """A fake 15 ms log of y_k = a y_{k-1} + b u_{k-1} driven by the sweep's sine as current."""
    t = np.arange(0.0, start_s + sweep.duration_s + 0.3, T)
    u = 2.0 * sweep.offset_angle(t - start_s) / sweep.amplitudes_rad.max()
    y = np.zeros_like(u)
    for k in range(1, len(t)):
        y[k] = a * y[k - 1] + b * u[k - 1]
    if seed is not None:
        y += np.random.default_rng(seed).normal(0.0, 1e-3, len(t))
    return t, u, y


def test_estimate_recovers_a_known_discrete_system():
    """G(e^{jwT}) = b e^{-jwT} / (1 - a e^{-jwT}) for y_k = a y_{k-1} + b u_{k-1}."""
    sw = fr.sine_sweep("rear_arm", pose=np.zeros(4), frequencies_rad_s=(2.2, 7.0, 22.0))
    a, b = 0.9, 0.05
    t, u, y = _first_order_log(sw, 0.4, a, b)
    est = fr.estimate(t, u, y, sw, 0.4)
    zi = np.exp(-1j * sw.frequencies_rad_s * T)
    G = b * zi / (1 - a * zi)
    assert np.abs(est.response / G - 1).max() < 2e-3
    assert est.output_explained.min() > 0.999


def test_log_path_aligns_the_sweep_and_shifts_the_current_one_frame():
    """A log whose 'measured current' of frame k+1 is the command of frame k, with the sweep starting at an
    unknown frame: align() finds it, and the estimate equals the one from the command."""
    sw = fr.sine_sweep("core", pose=np.zeros(4), frequencies_rad_s=(3.0, 11.0))
    start = 0.6  # 40 frames
    t, u, y = _first_order_log(sw, start, seed=5)
    cmd = np.zeros((len(t), 4))
    cmd[:, 2] = sw.offset_angle(t - start)
    cur = np.zeros((len(t), 4))
    cur[1:, 2] = u[:-1]
    meas = np.zeros((len(t), 4))
    meas[:, 2] = y
    log = LabLog(t, ("gripper", "rear_arm", "core", "front_arm"), cmd, meas, cur, np.abs(cur).sum(axis=1), source="synthetic")
    assert fr.align(t, cmd[:, 2], sw) == pytest.approx(start, abs=1e-9)
    from_log = fr.estimate_from_log(log, sw)
    from_cmd = fr.estimate(t, u, y, sw, start)
    assert from_log.meta["start_s"] == pytest.approx(start)
    assert np.abs(from_log.response / from_cmd.response - 1).max() < 1e-3


@pytest.fixture(scope="module")
def arm_sweep():
    return fr.sine_sweep("rear_arm")


@pytest.fixture(scope="module")
def arm_record(arm_sweep):
    return fr.simulate_sweep(arm_sweep)


@pytest.mark.parametrize("joint", ["rear_arm", "core"])
def test_frictionless_twin_sweep_is_the_linearised_model(joint):
    """Without dry friction and with a negligible gap the twin is linear: its sweep is the ZOH model within
    0.2 dB and 1.5 deg (what remains is the twin's 1 ms explicit integration, a lead of about 0.9 ms)."""
    p = Params().replace({f"{joint}.static_friction": 0.0, f"{joint}.coulomb_friction": 0.0, f"{joint}.link_friction": 0.0,
                          f"{joint}.backlash": 1e-4})
    sw = fr.sine_sweep(joint, velocity_rad_s=0.1 if joint != "core" else 0.2)
    est = fr.estimate_from_record(fr.simulate_sweep(sw, p), sw)
    ratio = est.response / actuator_model(p, joint).discrete_response(sw.frequencies_rad_s)
    assert np.abs(20 * np.log10(np.abs(ratio))).max() < 0.2
    assert np.abs(np.degrees(np.angle(ratio))).max() < 1.5
    assert est.output_explained.min() > 0.9999


def test_twin_sweep_follows_the_describing_function_model(arm_sweep, arm_record):
    """With friction: the arm's sweep matches the model with Coulomb friction as 4 F_c/(pi a w) within 1 dB and
    5 deg at every frequency; the purely linear model is 10 dB too high at 2.2 rad/s, where friction dominates,
    and within 1.5 dB in magnitude only at 22 rad/s, where the inertia's impedance exceeds twice the friction's."""
    est = fr.estimate_from_record(arm_record, arm_sweep)
    model = actuator_model(Params(), "rear_arm")
    w, amp = arm_sweep.frequencies_rad_s, arm_sweep.amplitudes_rad
    df = est.response / model.equivalent(amp, w)
    assert np.abs(20 * np.log10(np.abs(df))).max() < 1.0
    assert np.abs(np.degrees(np.angle(df))).max() < 5.0
    lin = est.response / model.discrete_response(w)
    ratio = (model.damping + 4 * model.coulomb_Nm / (math.pi * amp * w)) / (model.inertia * w)
    assert ratio[0] > 5 and ratio[-1] < 0.5
    assert 20 * math.log10(abs(lin[0])) < -10.0
    assert abs(20 * math.log10(abs(lin[-1]))) < 1.5
    # the gap stays closed under gravity, the fits are clean
    assert np.all(model.backlash_preloaded(amp, w))
    assert est.output_explained.min() > 0.99


def test_record_estimates_agree_whichever_current_is_the_input(arm_sweep, arm_record):
    """The armature current taken one frame later (what a lab log gives) estimates the same plant as the command."""
    a = fr.estimate_from_record(arm_record, arm_sweep, input="current_cmd")
    b = fr.estimate_from_record(arm_record, arm_sweep, input="current_signed")
    r = b.response / a.response
    assert np.abs(20 * np.log10(np.abs(r))).max() < 0.05
    assert np.abs(np.degrees(np.angle(r))).max() < 0.5
    # and a log written from the record (ideal sensors) is read back to the same estimate
    log = LabLog.from_record(arm_record, source="twin, ideal sensors")
    c = fr.estimate_from_log(log, arm_sweep)
    assert c.meta["start_s"] == pytest.approx(arm_record.trajectory_window_s[0], abs=T)
    assert np.abs(c.response / b.response - 1).max() < 2e-3


def test_the_same_sweep_gives_identical_estimates(arm_sweep, arm_record):
    again = fr.estimate_from_record(fr.simulate_sweep(arm_sweep), arm_sweep)
    assert np.array_equal(again.response, fr.estimate_from_record(arm_record, arm_sweep).response)


def test_estimate_reports_windows_the_data_do_not_cover(arm_sweep, arm_record):
    short = arm_record.time_s < 10.0
    with pytest.raises(IdentificationError, match="before the fit window"):
        fr.estimate(arm_record.time_s[short], arm_record.signals["current_cmd"][short, 1], arm_record.theta[short, 1], arm_sweep, 0.3)
    with pytest.raises(IdentificationError, match="unknown joint"):
        fr.sine_sweep("elbow")


def test_core_backlash_held_by_bearing_friction_acts_as_a_play_operator():
    """The core's output bearing friction and light gap damper (the defaults): the gap holds the link at each
    reversal (backlash_mode 'play'; with the arms' damped gap and no bearing friction it would be dragged),
    and the model with the play operator's describing function follows the sweep within 2 dB and 18 deg
    where the friction-only model is further off (1.5 dB and 12 deg with the earlier 1.5 N m s/rad gap damper and
    1 N m bearing; the 2.5 N m s/rad damper and 2.5 N m bearing, which keep the Table A.4 loop out of its limit cycle
    in the gap, pass a little torque inside the gap and lag more at the lowest frequencies: 1.7 dB, 16.9 deg)."""
    from dataclasses import replace

    p = Params()
    damped = Params().replace({"core.link_friction": 0.0, "core.backlash_damping": 20.0})
    sw = fr.sine_sweep("core", frequencies_rad_s=fr.FREQUENCIES_RAD_S[::2])
    model = actuator_model(p, "core")
    w, amp = sw.frequencies_rad_s, sw.amplitudes_rad
    assert {model.backlash_mode(a, x) for a, x in zip(amp, w)} == {"play"}
    assert {actuator_model(damped, "core").backlash_mode(a, x) for a, x in zip(amp, w)} <= {"dragged", "closed"}
    est = fr.estimate_from_record(fr.simulate_sweep(sw, p), sw)
    play = est.response / model.equivalent(amp, w)
    assert np.abs(20 * np.log10(np.abs(play))).max() < 2.0
    assert np.abs(np.degrees(np.angle(play))).max() < 18.0
    no_gap = est.response / replace(model, backlash_rad=0.0).equivalent(amp, w)
    assert np.abs(np.angle(no_gap)).max() > np.abs(np.angle(play)).max() + math.radians(5.0)
